"""Run a pose regressor over a dataset in batches (the evaluation and validation path)."""
from __future__ import annotations

from typing import Callable, Optional, Tuple

import numpy as np
import torch

from .datasets.base import PoseDataset
from .preprocessing import Preprocessing, TrainingFrames

Regressor = Callable[[torch.Tensor], Tuple[torch.Tensor, torch.Tensor]]


@torch.no_grad()
def predict_dataset(regressor: Regressor, dataset: PoseDataset, preprocessing: Preprocessing,
                    batch_size: int = 32, device: str = "cpu",
                    frames: Optional[TrainingFrames] = None) -> Tuple[np.ndarray, np.ndarray]:
    """Positions [N,3] and quaternions [N,4] for every frame (resize + centre crop).

    Pass ``frames`` to reuse a cache of resized images across calls (validation each epoch).
    """
    frames = frames or TrainingFrames(dataset, preprocessing, random_crop=False)
    positions, quaternions = [], []
    for start in range(0, len(frames), batch_size):
        batch = torch.stack([frames[i][0] for i in range(start, min(start + batch_size, len(frames)))])
        t, q = regressor(batch.to(device))
        positions.append(t.cpu().double().numpy())
        quaternions.append(q.cpu().double().numpy())
    if not positions:
        return np.zeros((0, 3)), np.zeros((0, 4))
    return np.concatenate(positions), np.concatenate(quaternions)
