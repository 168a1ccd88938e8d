"""The geometric pose over a dataset (what eval and the benchmarks score) and the map's fits on the
validation frames: the sigma calibration of the geometric pose and how far it may lie from the network's
prior (docs/geometric.md, "Calibration")."""
from __future__ import annotations

import logging
from typing import Any, Dict, List, Optional, Tuple

import numpy as np

from ..data.datasets.base import PoseDataset
from ..runtime.geometric_pose import GEOMETRIC, GeometricAnswer, GeometricRefiner, capped_sigma
from ..runtime.intrinsics import CameraIntrinsics
from ..runtime.named_outputs import REFINED, REGRESSION, NamedOutputModel
from ..runtime.uncertainty import DEFAULT_LEVEL, calibration_warning, conformal_factor, fit_covariance
from ..runtime.vocabulary import Prediction
from ..geometry import orientation_error_deg, planar_error
from .inference import batches, concatenate

LOG = logging.getLogger("eposenet.geometric")
PRIOR_LIMIT_SCALE = 3.0    # the prior may be off by this many times its validation 95% error quantile
PRIOR_LIMIT_FLOOR = (0.25, 5.0)  # (m, deg): never tighter


def geometric_dataset(model: NamedOutputModel, refiner: GeometricRefiner, dataset: PoseDataset,
                      intrinsics: Optional[CameraIntrinsics] = None, batch_size: int = 16,
                      check_prior: bool = True) -> Tuple[Dict[str, Prediction], List[GeometricAnswer]]:
    """Every frame's regression, lookup and refined pose and, under GEOMETRIC, the pose published with the map
    (the geometric pose where accepted, else the refined one), with each frame's geometric outcome;
    ``check_prior`` false accepts a geometric pose however far from the prior."""
    wanted = refiner.settings.retrieved_frames
    parts: Dict[str, List[Prediction]] = {}
    answers: List[GeometricAnswer] = []
    published: List[Prediction] = []
    index = 0
    for batch, views in batches(model, dataset, batch_size):
        variants, frames = model.variants_and_frames(batch, views, wanted)
        if REFINED not in variants:
            raise ValueError("the geometric pose needs a model file with retrieval data (export without "
                             "--no-retrieval)")
        for row in range(len(batch)):
            prior = [v[row] if v is not None else None for v in variants[REFINED]]
            rgb = dataset.load_image(index)
            answer = (refiner.refine(rgb, *prior, frames[row], intrinsics) if check_prior else
                      refiner.solve(rgb, frames[row], intrinsics))
            answers.append(answer)
            published.append(Prediction(answer.position[None], answer.quaternion[None],
                                        None if answer.sigma is None else answer.sigma[None])
                             if answer.accepted else Prediction(*[None if v is None else v[row:row + 1]
                                                                  for v in variants[REFINED]]))
            index += 1
        for name, prediction in variants.items():
            parts.setdefault(name, []).append(prediction)
    combined = {name: concatenate(predictions) for name, predictions in parts.items()}
    return {**combined, GEOMETRIC: _stacked(published)}, answers


def _stacked(parts: List[Prediction]) -> Prediction:
    """One Prediction of single frames whose sigma some may lack (NaN there; None when all lack one)."""
    sigma = None if all(p.sigma is None for p in parts) else np.concatenate(
        [np.full((1, 2), np.nan) if p.sigma is None else np.asarray(p.sigma, np.float64).reshape(1, 2) for p in parts])
    return Prediction(np.concatenate([p.position for p in parts]), np.concatenate([p.quaternion for p in parts]),
                      sigma)


def geometric_calibration(errors: np.ndarray, raw: np.ndarray, inliers: np.ndarray, planar: np.ndarray
                          ) -> Dict[str, Any]:
    """The map's calibration from the held-out frames localized geometrically: their error norms [N, 2] (m, rad),
    their PnP fits' own sigma [N, 2], inlier counts [N] and planar errors [N, 2] (x-y m, yaw rad). The inlier cap
    is their median count, so no frame is promised more from its inliers than these frames showed
    (runtime/geometric_pose.capped_sigma); the sigma factors are split conformal at 95% on the capped sigma,
    with the covariance fit of the sigma they give."""
    cap = float(np.median(inliers))
    capped = np.stack([capped_sigma(r, int(n), cap) for r, n in zip(raw, inliers)])
    factors = np.array([conformal_factor(errors[:, axis], capped[:, axis]) for axis in (0, 1)])
    covariance = fit_covariance(errors, capped * factors, planar)
    return {"position": float(factors[0]), "orientation": float(factors[1]), "method": "conformal",
            "level": DEFAULT_LEVEL, "frames": int(len(errors)), "inlier_cap": cap, "covariance": covariance.to_dict()}


def calibrate_map(model: NamedOutputModel, refiner: GeometricRefiner, val: PoseDataset,
                  intrinsics: Optional[CameraIntrinsics] = None) -> Dict[str, float]:
    """Fit the map's calibration and prior limits on the held-out frames ``val`` (the run's calibration frames,
    or its validation frames; in the map's metadata), which the model's database (the training frames) does not
    hold, so that none retrieves itself; the report gives what was fitted and the held-out frames' medians."""
    variants, answers = geometric_dataset(model, refiner, val, intrinsics, check_prior=False)
    refined, truth = variants[REFINED], (val.positions, val.quaternions)
    shift = np.linalg.norm(refined.position - truth[0], axis=1)
    turn = orientation_error_deg(refined.quaternion, truth[1])
    # no two orientations lie more than 180 deg apart, so a wider orientation limit is none and is written as 180
    limits = [max(PRIOR_LIMIT_FLOOR[0], PRIOR_LIMIT_SCALE * float(np.quantile(shift, DEFAULT_LEVEL))),
              min(180.0, max(PRIOR_LIMIT_FLOOR[1], PRIOR_LIMIT_SCALE * float(np.quantile(turn, DEFAULT_LEVEL))))]
    accepted = np.array([a.accepted for a in answers])
    report = {"frames": len(val), "accepted": int(accepted.sum()), "prior_limit_m": limits[0],
              "prior_limit_deg": limits[1], "regression_position_m": float(np.median(
                  np.linalg.norm(variants[REGRESSION].position - truth[0], axis=1)))}
    calibration = None
    if accepted.sum() >= 2:
        geometric = variants[GEOMETRIC]
        errors = np.stack([np.linalg.norm(geometric.position[accepted] - truth[0][accepted], axis=1),
                           np.radians(orientation_error_deg(geometric.quaternion[accepted], truth[1][accepted]))], 1)
        planar = planar_error(geometric.position[accepted], geometric.quaternion[accepted], truth[0][accepted],
                              truth[1][accepted])
        kept = [a for a in answers if a.accepted]
        calibration = geometric_calibration(errors, np.array([a.raw_sigma for a in kept]),
                                            np.array([a.inliers for a in kept]), planar)
        report.update(geometric_position_m=float(np.median(errors[:, 0])),
                      geometric_orientation_deg=float(np.degrees(np.median(errors[:, 1]))))
        warning = calibration_warning(int(accepted.sum()))
        if warning:
            LOG.warning("geometric sigma: %s", warning)
    else:
        LOG.warning("geometric sigma left uncalibrated: %d of %d held-out frames localized geometrically",
                    accepted.sum(), len(val))
    refiner.map.metadata.update(calibration=calibration, prior_limits=limits)
    refiner.factors = None if calibration is None else np.array([calibration["position"], calibration["orientation"]])
    refiner.inlier_cap = None if calibration is None else calibration["inlier_cap"]
    return report
