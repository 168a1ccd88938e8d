"""Validation during training: every rank predicts its share of the held-out frames, rank 0 scores them.

For a model with per-frame uncertainty, each validation also fits the
calibration factors (see :mod:`eposenet_core.runtime.uncertainty`) that the
checkpoint of that epoch carries, on the run's calibration frames where it
holds some out.
"""
from __future__ import annotations

from typing import Dict, Optional, Tuple

import numpy as np
import torch

from ..data.datasets import PoseDataset
from ..data.datasets.base import SubsetDataset
from .distributed import DistContext
from ..evaluation.inference import predict_dataset
from ..evaluation.metrics import PoseErrors
from ..models.epose_net import EPoseNet
from ..runtime.model_files import TorchPoseModel
from ..runtime.preprocessing import Preprocessing
from ..data.training_frames import TrainingFrames
from ..runtime.uncertainty import fit_calibration


class _Share:
    """This process's interleaved share of a set of held-out frames, cached once."""

    def __init__(self, frames: PoseDataset, preprocessing: Preprocessing, dist: DistContext, cache_dir, name: str):
        self.frames = frames
        self.dist = dist
        self.indices = np.arange(dist.rank, len(frames), dist.world_size)
        self.share = SubsetDataset(frames, self.indices)
        self.cache = TrainingFrames(self.share, preprocessing, random_crop=False, cache_dir=cache_dir,
                                    name=f"{name}-{dist.rank}")

    def predict(self, dense: TorchPoseModel, batch_size: int) -> Tuple[PoseErrors, Optional[np.ndarray]]:
        """The errors of ``dense`` on all the frames (gathered from every rank, in order) and its raw scales."""
        prediction = predict_dataset(dense, self.share, batch_size=batch_size, frames=self.cache)
        parts = self.dist.gather((self.indices, *prediction))
        order = np.argsort(np.concatenate([p[0] for p in parts]))
        positions, quats = (np.concatenate([p[k] for p in parts])[order] for k in (1, 2))
        errors = PoseErrors.between(positions, quats, self.frames.positions, self.frames.quaternions)
        scales = None if parts[0][3] is None else np.concatenate([p[3] for p in parts])[order]
        return errors, scales


class Validator:
    """The validation frames (and the calibration frames, when the run holds some out) and how to score a
    model on them: the validation frames give the ``val_*`` statistics that choose best.ckpt, the calibration
    frames alone the sigma calibration (docs/training.md, "The calibration split")."""

    def __init__(self, val: PoseDataset, preprocessing: Preprocessing, dist: DistContext, batch_size: int,
                 cache_dir=None, calibration: str = "conformal", calibration_frames: Optional[PoseDataset] = None):
        self.calibration = calibration
        self.preprocessing = preprocessing
        self.batch_size = batch_size
        self.scored = _Share(val, preprocessing, dist, cache_dir, "val")
        self.calibrating = (self.scored if calibration_frames is None
                            else _Share(calibration_frames, preprocessing, dist, cache_dir, "calibration"))

    def __call__(self, model: EPoseNet, device: torch.device) -> Tuple[Dict[str, float], Optional[Dict[str, float]]]:
        """(``val_*`` statistics, uncertainty calibration or None) of ``model``."""
        # no calibration yet: a model with uncertainty gives its raw scales exp(log_scale) as sigma
        dense = TorchPoseModel(model.export().to(device), self.preprocessing, {}, str(device))
        errors, scales = self.scored.predict(dense, self.batch_size)
        stats = {"val_" + k: v for k, v in errors.summary().items() if k != "n_frames"}
        if not model.config.uncertainty:
            return stats, None
        if self.calibrating is not self.scored:
            errors, scales = self.calibrating.predict(dense, self.batch_size)
        calibration = fit_calibration(errors.position_m, np.radians(errors.orientation_deg), scales,
                                      self.calibration, planar=errors.planar)
        stats.update({f"val_{k}_sigma_factor": calibration[k] for k in ("position", "orientation")})
        return stats, calibration
