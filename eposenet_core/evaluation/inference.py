"""Run a pose model over a dataset in batches (the evaluation, validation and retrieval-building path)."""
from __future__ import annotations

from typing import Dict, Iterator, List, Optional, Sequence, Tuple

import numpy as np
import torch

from ..data.datasets.base import PoseDataset
from ..runtime.appearance import canonical_thumbnails
from ..runtime.named_outputs import NamedOutputModel
from ..runtime.retrieval import CROP_VIEW, SQUARE_VIEW
from ..runtime.loader import PoseModel
from ..runtime.vocabulary import DESCRIPTOR_OUTPUT, PHASE_OUTPUT, Prediction
from ..data.training_frames import TrainingFrames


def batches(model: PoseModel, dataset: PoseDataset, batch_size: int = 32,
            frames: Optional[TrainingFrames] = None) -> Iterator[Tuple[np.ndarray, np.ndarray]]:
    """The dataset's frames as (network input batch [B, 3, S, S] (resize + centre crop), key views
    [B, 3, V, V] (the resized frames' centred squares, what square-keyed retrieval compares)).

    Pass ``frames`` to reuse a cache of resized images across calls (validation each epoch).
    """
    frames = frames or TrainingFrames(dataset, model.preprocessing, random_crop=False)
    for start in range(0, len(frames), batch_size):
        indices = range(start, min(start + batch_size, len(frames)))
        yield (torch.stack([frames[i][0] for i in indices]).numpy(),
               np.stack([frames.key_view(i) for i in indices]))


def concatenate(parts: List[Prediction]) -> Prediction:
    """One Prediction (float64) of per-batch ones."""
    if not parts:
        return Prediction(np.zeros((0, 3)), np.zeros((0, 4)))
    sigma = None if parts[0].sigma is None else np.concatenate([p.sigma for p in parts]).astype(np.float64)
    return Prediction(np.concatenate([p.position for p in parts]).astype(np.float64),
                      np.concatenate([p.quaternion for p in parts]).astype(np.float64), sigma)


def predict_dataset(model: PoseModel, dataset: PoseDataset, batch_size: int = 32,
                    frames: Optional[TrainingFrames] = None) -> Prediction:
    """The model's answer (positions [N,3], quaternions [N,4] and, for models with uncertainty, sigmas
    [N,2]) for every frame."""
    return concatenate([model.predict(batch, views) for batch, views in batches(model, dataset, batch_size, frames)])


def predict_variants_dataset(model: PoseModel, dataset: PoseDataset, batch_size: int = 32) -> Dict[str, Prediction]:
    """Every frame's regressed pose and, for a model file with retrieval data, its lookup and refined pose."""
    parts: Dict[str, List[Prediction]] = {}
    for batch, views in batches(model, dataset, batch_size):
        for name, prediction in model.predict_variants(batch, views).items():
            parts.setdefault(name, []).append(prediction)
    return {name: concatenate(predictions) for name, predictions in parts.items()}


def describe_dataset(model: NamedOutputModel, dataset: PoseDataset, batch_size: int = 32,
                     frames: Optional[TrainingFrames] = None, appearance_offsets: Optional[Sequence[float]] = None,
                     key_view: str = SQUARE_VIEW) -> Tuple[Prediction, np.ndarray, np.ndarray]:
    """Every frame's regressed pose, retrieval key and roll phase [N] (a model exported with the retrieval
    outputs, see model.DescribedEPoseNet). The key is the network's descriptor [N, D] or, given
    ``appearance_offsets`` (deg), the roll-canonical thumbnails at those offsets [N, O, D] of the frame's
    ``key_view`` (SQUARE_VIEW, what new databases key, or CROP_VIEW, the network's input crop)."""
    poses, descriptors, phases = [], [], []
    for batch, views in batches(model, dataset, batch_size, frames):
        values = model.run(batch)
        if DESCRIPTOR_OUTPUT not in values:
            raise ValueError("this model file has no descriptor output (exported before retrieval); export it again")
        poses.append(model.regression(values))
        descriptors.append(values[DESCRIPTOR_OUTPUT] if appearance_offsets is None else
                           canonical_thumbnails(batch if key_view == CROP_VIEW else views, values[PHASE_OUTPUT],
                                                appearance_offsets))
        phases.append(values[PHASE_OUTPUT])
    if not poses:
        raise ValueError("no frames to describe")
    return concatenate(poses), np.concatenate(descriptors), np.concatenate(phases)
