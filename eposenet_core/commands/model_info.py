"""``eposenet-model-info``: print the parameter counts of E-PoseNet and its dense export; with ``--model
FILE``, what that file answers and the covariance fit of each answer (the rejection thresholds to set in
robot_localization, docs/node.md "Covariance")."""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import List, Optional

from ..models.backbone import KERNELS
from ..models.epose_net import ModelConfig, parameter_report
from ..runtime.answer_covariance import answer_fits
from ..runtime.geometric_pose import refiner_for
from ..runtime.loader import describe_model, load_pose_model
from ..runtime.uncertainty import REJECTION_DIMENSIONS, REJECTION_LEVELS
from ..training.trainer import default_kernels
from .common import run_cli


def covariance_lines(path: Path) -> List[str]:
    """What the model file at ``path`` answers, and per answer with a sigma its variance ratios and the
    Mahalanobis distances that keep 90 / 95 / 99% of good fixes; the refined sigma's factors per bin where it
    is calibrated so (``eposenet-export --sigma-bins``) and the map's inlier cap where it states one."""
    model = load_pose_model(path)
    refiner = refiner_for(path, model)
    fits = answer_fits(model, True, refiner)
    lines = [f"{path}: {describe_model(model.metadata)}"]
    if not fits:
        return lines + ["no per-frame uncertainty: pose_with_covariance carries the node's fixed diagonal "
                        "(position_variance, orientation_variance)"]
    levels = " / ".join(f"{100 * level:g}%" for level in REJECTION_LEVELS)
    lines.append(f"{'answer':<11} {'variance ratio (pos, ori)':>26}  rejection thresholds at {levels}: "
                 + ", ".join(REJECTION_DIMENSIONS) + " (frames)")
    for answer, fit in fits.items():
        if fit is None:
            lines.append(f"{answer:<11} no covariance fit (a file from before the fits): export again from a "
                         "checkpoint trained since")
            continue
        ratio = f"{fit.variance_ratio[0]:.3f}, {fit.variance_ratio[1]:.3f}"
        thresholds = ", ".join("/".join(f"{t:.2f}" for t in fit.thresholds[name]) if name in fit.thresholds
                               else "none (a fit from before the planar thresholds)" for name in REJECTION_DIMENSIONS)
        lines.append(f"{answer:<11} {ratio:>26}  {thresholds} ({fit.frames})")
    widening = getattr(getattr(model, "retrieval", None), "widening", None)
    if widening is not None and widening.bins is not None:
        position, orientation = (", ".join(f"{factor:.3g}" for factor in b.factors) for b in widening.bins)
        lines.append(f"the refined sigma is calibrated per {len(widening.bins[0].factors)} bins of its uncalibrated "
                     f"value (--sigma-bins), factors lowest bin first: position {position}; orientation {orientation}")
    if refiner is not None and refiner.inlier_cap is not None:
        lines.append(f"the geometric sigma stops shrinking past {refiner.inlier_cap:g} PnP inliers (its calibration "
                     "frames' median count, docs/geometric.md)")
    return lines


def main(argv: Optional[List[str]] = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--group-order", type=int, nargs="+", default=[8, 1],
                        help="rotation group orders N to report (1 = classical ResNet18 PoseNet)")
    parser.add_argument("--width", type=float, default=1.0, help="channel width multiplier")
    parser.add_argument("--kernels", choices=KERNELS,
                        help="escnn block convolutions (default: the trainer's for each N, e2wrn for N > 4)")
    parser.add_argument("--model", type=Path, metavar="FILE",
                        help="an exported model file or checkpoint: print what it answers and its covariance fits "
                        "instead")
    args = parser.parse_args(argv)
    if args.model is not None:
        return run_cli("eposenet-model-info", lambda _: print("\n".join(covariance_lines(args.model))) or 0)
    if any(n < 1 for n in args.group_order) or args.width <= 0:
        parser.error("group orders must be >= 1 and the width > 0")
    print(f"{'N':>3} {'width':>6} {'kernels':>7} {'backbone trainable':>19} {'backbone exported':>18} "
          f"{'model trainable':>16} {'model exported':>15}")
    for n in args.group_order:
        kernels = args.kernels or default_kernels(n)
        r = parameter_report(ModelConfig(group_order=n, width=args.width, kernels=kernels))
        print(f"{r.group_order:>3} {r.width:>6g} {kernels:>7} {r.backbone_trainable:>19,} "
              f"{r.backbone_exported:>18,} {r.model_trainable:>16,} {r.model_exported:>15,}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
