"""``eposenet-model-info``: print the parameter counts of E-PoseNet and its dense export."""
from __future__ import annotations

import argparse
from typing import List, Optional

from ..models.backbone import KERNELS
from ..models.epose_net import ModelConfig, parameter_report
from ..training.trainer import default_kernels


def main(argv: Optional[List[str]] = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--group-order", type=int, nargs="+", default=[8, 1],
                        help="rotation group orders N to report (1 = classical ResNet18 PoseNet)")
    parser.add_argument("--width", type=float, default=1.0, help="channel width multiplier")
    parser.add_argument("--kernels", choices=KERNELS,
                        help="escnn block convolutions (default: the trainer's for each N, e2wrn for N > 4)")
    args = parser.parse_args(argv)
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
