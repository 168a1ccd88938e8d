"""Frames decoded and resized once, kept in one file on disk instead of in memory.

Training reads every frame each epoch; decoding a JPEG or a bag message each
time would starve the model, and keeping the decoded frames in memory does
not scale (a 10-minute 720p bag at 30 Hz is ~50 GB decoded). The cache holds
the frames at the training resolution, read back with ``os.pread``: nothing
is mapped, so the process's memory stays flat however long the data is, and
the page cache serves repeated epochs. It pickles without its file handle, so
DataLoader worker processes open their own.
"""
from __future__ import annotations

import logging
import os
import tempfile
import time
from pathlib import Path
from typing import Callable, Dict, Optional

import numpy as np

from .datasets.base import PoseDataset

LOG = logging.getLogger(__name__)
PROGRESS_PERIOD_S = 10.0


class FrameCache:
    """uint8 RGB frames of ``dataset`` after ``transform`` (the resize), indexed like the dataset.

    The cache file lives in a folder of its own, made inside ``directory`` (or
    the system's temporary folder) and removed with the cache, so runs that
    share a ``--cache-dir`` never touch each other's frames.
    """

    def __init__(self, dataset: PoseDataset, transform: Callable[[np.ndarray], np.ndarray],
                 directory: Optional[Path] = None, name: str = "frames"):
        if directory is not None:
            Path(directory).mkdir(parents=True, exist_ok=True)
        self._tmp = tempfile.TemporaryDirectory(prefix="eposenet-cache-", dir=directory)
        self.path = Path(self._tmp.name) / f"{name}.u8"
        n = len(dataset)
        self.offsets = np.zeros(n + 1, dtype=np.int64)
        self.shapes = np.zeros((n, 3), dtype=np.int64)
        start = last_report = time.monotonic()
        count = 0
        with open(self.path, "wb") as stream:
            for index, image in enumerate(dataset.iter_images()):
                frame = np.ascontiguousarray(transform(image), dtype=np.uint8)
                stream.write(frame.tobytes())
                self.shapes[index] = frame.shape
                self.offsets[index + 1] = self.offsets[index] + frame.nbytes
                count += 1
                if time.monotonic() - last_report > PROGRESS_PERIOD_S:
                    last_report = time.monotonic()
                    LOG.info("caching %s: %d/%d frames (%.0f frames/s)", name, count, n,
                             count / (last_report - start))
        if count != n:
            raise ValueError(f"{dataset.summary().get('format')}: expected {n} images, read {count}")
        self._fd: Optional[int] = None

    def __len__(self) -> int:
        return len(self.shapes)

    def __getitem__(self, index: int) -> np.ndarray:
        if self._fd is None:
            self._fd = os.open(self.path, os.O_RDONLY)
        size = int(self.offsets[index + 1] - self.offsets[index])
        data = os.pread(self._fd, size, int(self.offsets[index]))
        return np.frombuffer(data, dtype=np.uint8).reshape(self.shapes[index])

    @property
    def nbytes(self) -> int:
        return int(self.offsets[-1])

    def __getstate__(self) -> Dict:
        state = dict(self.__dict__)
        state["_fd"] = None
        state.pop("_tmp", None)  # only the creating process removes the folder
        return state

    def __del__(self) -> None:
        if getattr(self, "_fd", None) is not None:
            os.close(self._fd)
            self._fd = None
