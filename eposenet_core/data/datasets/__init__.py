"""Posed-image datasets: 7-Scenes, Cambridge Landmarks, rosbag2 MCAP bags and the synthetic scene.

Each yields RGB uint8 images with camera-to-world poses (position and a
(w, x, y, z) quaternion); :func:`open_dataset` picks the format from what
is at the given path.
"""
from .base import PoseDataset, PosedFrame
from .detect import DatasetOptions, detect_format, open_dataset

__all__ = ["PoseDataset", "PosedFrame", "DatasetOptions", "detect_format", "open_dataset"]
