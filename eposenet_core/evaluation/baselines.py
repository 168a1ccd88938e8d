"""Reference answers every accuracy table sets beside E-PoseNet.

- mean pose: always answer the mean training pose;
- nearest neighbour: answer the pose of the training image whose downsampled
  pixels are closest, the image-retrieval baseline that Sattler et al. (CVPR
  2019) showed absolute pose regression resembles.
"""
from __future__ import annotations

from typing import Tuple

import numpy as np

from ..data.datasets.base import PoseDataset
from ..runtime.frame_thumbnails import THUMBNAIL, thumbnail
from .metrics import PoseErrors, mean_pose_errors


def thumbnails(dataset: PoseDataset, size: Tuple[int, int] = THUMBNAIL) -> np.ndarray:
    """[N, w*h*3] zero-mean, unit-norm vectors of each image shrunk to ``size`` (area filter)."""
    return np.stack([thumbnail(image, size) for image in dataset.iter_images()])


def nearest_neighbour_errors(train: PoseDataset, test: PoseDataset, size: Tuple[int, int] = THUMBNAIL) -> PoseErrors:
    """Errors of answering the pose of the closest training thumbnail (L2 on normalised pixels)."""
    a, b = thumbnails(train, size), thumbnails(test, size)
    nearest = np.argmin(((b ** 2).sum(1)[:, None] - 2 * b @ a.T + (a ** 2).sum(1)[None]), axis=1)
    return PoseErrors.between(train.positions[nearest], train.quaternions[nearest], test.positions, test.quaternions)


def baseline_rows(train: PoseDataset, test: PoseDataset):
    """Table rows (name, summary) of both baselines."""
    mean = mean_pose_errors(train.positions, train.quaternions, test.positions, test.quaternions)
    return [("mean training pose", mean.summary()),
            ("nearest neighbour (16x12 px)", nearest_neighbour_errors(train, test).summary())]
