"""Validation during training: every rank predicts its share of the held-out frames, rank 0 scores them.

For a model with per-frame uncertainty, each validation also fits the
calibration factors (see :mod:`eposenet_core.runtime.uncertainty`) that the
checkpoint of that epoch carries.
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


class Validator:
    """The validation frames of this process (cached once) and how to score a model on all of them."""

    def __init__(self, val: PoseDataset, preprocessing: Preprocessing, dist: DistContext, batch_size: int,
                 cache_dir=None, calibration: str = "conformal"):
        self.val = val
        self.calibration = calibration
        self.preprocessing = preprocessing
        self.dist = dist
        self.batch_size = batch_size
        # each rank validates an interleaved share of the validation frames
        self.indices = np.arange(dist.rank, len(val), dist.world_size)
        self.share = SubsetDataset(val, self.indices)
        self.frames = TrainingFrames(self.share, preprocessing, random_crop=False, cache_dir=cache_dir,
                                     name=f"val-{dist.rank}")

    def __call__(self, model: EPoseNet, device: torch.device) -> Tuple[Dict[str, float], Optional[Dict[str, float]]]:
        """(``val_*`` statistics, uncertainty calibration or None) of ``model`` on the whole validation set."""
        # no calibration yet: a model with uncertainty gives its raw scales exp(log_scale) as sigma
        dense = TorchPoseModel(model.export().to(device), self.preprocessing, {}, str(device))
        prediction = predict_dataset(dense, self.share, batch_size=self.batch_size, frames=self.frames)
        parts = self.dist.gather((self.indices, *prediction))
        order = np.argsort(np.concatenate([p[0] for p in parts]))
        positions, quats = (np.concatenate([p[k] for p in parts])[order] for k in (1, 2))
        errors = PoseErrors.between(positions, quats, self.val.positions, self.val.quaternions)
        stats = {"val_" + k: v for k, v in errors.summary().items() if k != "n_frames"}
        if not model.config.uncertainty:
            return stats, None
        scales = np.concatenate([p[3] for p in parts])[order]
        calibration = fit_calibration(errors.position_m, np.radians(errors.orientation_deg), scales,
                                      self.calibration)
        stats.update({f"val_{k}_sigma_factor": calibration[k] for k in ("position", "orientation")})
        return stats, calibration
