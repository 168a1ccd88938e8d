"""Run a pose model over a dataset in batches (the evaluation and validation path)."""
from __future__ import annotations

from typing import Optional, Tuple

import numpy as np
import torch

from .datasets.base import PoseDataset
from .pose_model import PoseModel
from .training_frames import TrainingFrames


def predict_dataset(model: PoseModel, dataset: PoseDataset, batch_size: int = 32,
                    frames: Optional[TrainingFrames] = None) -> Tuple[np.ndarray, np.ndarray]:
    """Positions [N,3] and quaternions [N,4] for every frame (resize + centre crop).

    Pass ``frames`` to reuse a cache of resized images across calls (validation each epoch).
    """
    frames = frames or TrainingFrames(dataset, model.preprocessing, random_crop=False)
    positions, quaternions = [], []
    for start in range(0, len(frames), batch_size):
        batch = torch.stack([frames[i][0] for i in range(start, min(start + batch_size, len(frames)))])
        t, q = model.predict(batch.numpy())
        positions.append(np.asarray(t, dtype=np.float64))
        quaternions.append(np.asarray(q, dtype=np.float64))
    if not positions:
        return np.zeros((0, 3)), np.zeros((0, 4))
    return np.concatenate(positions), np.concatenate(quaternions)
