"""The dataset interface every loader implements."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, Iterator, Optional, Tuple

import numpy as np

from ...runtime.uncertainty import CALIBRATION_FRAMES


@dataclass
class PosedFrame:
    """One RGB uint8 image (H, W, 3) with its camera-to-world pose and, for bags, its stamp."""

    image: np.ndarray
    position: np.ndarray
    quaternion: np.ndarray
    stamp_ns: Optional[int] = None


class PoseDataset:
    """A sequence of posed frames whose poses are known without loading the images.

    Subclasses fill ``positions`` [N,3] and ``quaternions`` [N,4] and implement
    :meth:`load_image`; ``sequence_ids`` [N] (when known) says which recording
    each frame belongs to. Bulk readers use :meth:`iter_images`, which a
    sequential source (a bag) implements as one pass. ``summary`` describes
    the data for model metadata.
    """

    positions: np.ndarray
    quaternions: np.ndarray
    stamps_ns: Optional[np.ndarray] = None
    sequence_ids: Optional[np.ndarray] = None
    # True where reading in order is the only cheap access (a bag); subsets then stream the source
    sequential = False

    def __len__(self) -> int:
        return len(self.positions)

    def load_image(self, index: int) -> np.ndarray:
        raise NotImplementedError

    def iter_images(self) -> Iterator[np.ndarray]:
        """Every image in index order; one image in memory at a time."""
        return (self.load_image(i) for i in range(len(self)))

    def has_depth(self) -> bool:
        """Whether :meth:`load_depth` gives each frame's depth."""
        return False

    def depth_registered(self) -> bool:
        """Whether that depth is registered to the colour image, so that a localization map may back-project
        its features through it by default (else it triangulates them; docs/geometric.md)."""
        return self.has_depth()

    def load_depth(self, index: int) -> np.ndarray:
        """Depth [m] along the optical axis, float32 [H, W], NaN where there is none."""
        raise NotImplementedError(f"{type(self).__name__} has no depth images")

    def __getitem__(self, index: int) -> PosedFrame:
        if not 0 <= index < len(self):
            raise IndexError(index)
        stamp = None if self.stamps_ns is None else int(self.stamps_ns[index])
        return PosedFrame(self.load_image(index), self.positions[index], self.quaternions[index], stamp)

    def summary(self) -> Dict:
        return {"format": type(self).__name__, "frames": len(self)}


class SubsetDataset(PoseDataset):
    """The frames of ``base`` at ``indices``, in that order."""

    def __init__(self, base: PoseDataset, indices: np.ndarray):
        self.base = base
        self.indices = np.asarray(indices, dtype=np.int64)
        self.positions = base.positions[self.indices]
        self.quaternions = base.quaternions[self.indices]
        self.stamps_ns = None if base.stamps_ns is None else base.stamps_ns[self.indices]
        self.sequence_ids = None if base.sequence_ids is None else base.sequence_ids[self.indices]

    def load_image(self, index: int) -> np.ndarray:
        return self.base.load_image(int(self.indices[index]))

    def has_depth(self) -> bool:
        return self.base.has_depth()

    def depth_registered(self) -> bool:
        return self.has_depth() and self.base.depth_registered()

    def load_depth(self, index: int) -> np.ndarray:
        return self.base.load_depth(int(self.indices[index]))

    @property
    def sequential(self) -> bool:  # type: ignore[override]
        return self.base.sequential

    def iter_images(self) -> Iterator[np.ndarray]:
        """A sequential base is streamed once (when the indices ascend); any other is read by index."""
        if self.base.sequential and len(self.indices) and np.all(np.diff(self.indices) > 0):
            wanted = iter(self.indices)
            target = next(wanted)
            for position, image in enumerate(self.base.iter_images()):
                if position == target:
                    yield image
                    target = next(wanted, None)
                    if target is None:
                        return
        else:
            yield from super().iter_images()

    def summary(self) -> Dict:
        return {**self.base.summary(), "frames": len(self)}


# how validation frames are held out of the training data (see held_out_split)
VALIDATION_SPLITS = ("auto", "sequence", "tail", "segments")
# 'auto' holds out whole sequences only where at least this many remain for training
MIN_TRAINING_SEQUENCES = 2
# 'segments' spreads each sequence's validation frames over this many runs of consecutive frames
SEGMENTS_PER_SEQUENCE = 6


def held_out_split(dataset: PoseDataset, fraction: float, mode: str = "auto"
                   ) -> Tuple[SubsetDataset, SubsetDataset]:
    """(training, validation) frames of ``dataset``, so model selection never sees the test split.

    'sequence' holds out the last whole sequences (recordings), about ``fraction`` of the frames and at
    least one sequence: a new route differs from the training routes the way deployment does, which
    frames next to training frames do not show. 'tail' holds out the last ``fraction`` of the frames of
    each sequence (at least one frame of every sequence with two or more). 'segments' holds out about
    ``fraction`` of each sequence as :data:`SEGMENTS_PER_SEQUENCE` runs spread evenly over it, so the
    validation frames see every part of the route rather than one place, and keeps the frames as far
    on either side of each run as the run is long out of both splits, so that a validation frame's
    nearest training frames come from another pass of the place, as a new route's do
    (docs/training.md). 'auto' is 'sequence' for data with three or more sequences, else 'tail'; a
    dataset without sequence ids is one sequence.
    """
    if not 0 < fraction < 1:
        raise ValueError(f"validation fraction must be in (0, 1), got {fraction}")
    if mode not in VALIDATION_SPLITS:
        raise ValueError(f"validation split must be one of {', '.join(VALIDATION_SPLITS)}, got '{mode}'")
    ids = dataset.sequence_ids if dataset.sequence_ids is not None else np.zeros(len(dataset), dtype=np.int64)
    sequences = list(dict.fromkeys(ids.tolist()))  # in order of appearance
    if mode == "auto":
        mode = "sequence" if len(sequences) > MIN_TRAINING_SEQUENCES else "tail"
    held = np.zeros(len(dataset), dtype=bool)
    if mode == "sequence":
        if len(sequences) < 2:
            raise ValueError(f"--val-split sequence needs two or more sequences; this data has {len(sequences)}")
        for sequence in reversed(sequences[1:]):  # the first sequence always stays for training
            held |= ids == sequence
            if held.sum() >= fraction * len(dataset):
                break
    elif mode == "tail":
        for sequence in sequences:
            members = np.flatnonzero(ids == sequence)
            if len(members) >= 2:
                count = min(len(members) - 1, max(1, int(round(len(members) * fraction))))
                held[members[-count:]] = True
    guard = np.zeros(len(dataset), dtype=bool)
    if mode == "segments":
        for sequence in sequences:
            _hold_segments(np.flatnonzero(ids == sequence), fraction, held, guard)
    if not held.any():
        raise ValueError(f"too few frames ({len(dataset)}) to hold out validation frames; pass --val-data")
    return SubsetDataset(dataset, np.flatnonzero(~held & ~guard)), SubsetDataset(dataset, np.flatnonzero(held))


# a calibration split of its own (docs/training.md): CALIBRATION_FRAMES by default where the data allows, and at
# most this share of the frames it is taken from (the training frames left by validation, or the validation data
# of --val-data), so a small dataset keeps its training frames
CALIBRATION_SHARE = {"training": 0.1, "validation": 0.5}
# a default split smaller than this is not held out: calibration falls back to the validation frames
MIN_CALIBRATION_FRAMES = 20
# (a run stores --calibration-frames as given, None for this default, and reopens its data by the rule below:
# changing the rule changes the frames of every stored run, so it needs a checkpoint version and a migration)


def default_calibration_frames(frames: int, source: str = "training") -> int:
    """How many of ``frames`` frames the default calibration split holds out (0: none, too few)."""
    count = min(CALIBRATION_FRAMES, int(CALIBRATION_SHARE[source] * frames))
    return count if count >= MIN_CALIBRATION_FRAMES else 0


def calibration_split(dataset: PoseDataset, frames: int) -> Tuple[SubsetDataset, SubsetDataset]:
    """(rest, calibration): about ``frames`` frames of ``dataset`` held out as the tail of each of its
    sequences (rounded per sequence). Whole sequences would leave most data one or two to train on, and spread
    segments with their guards would cost three times the frames they hold (docs/training.md, "The
    calibration split")."""
    if not 0 < frames <= len(dataset) // 2:
        raise ValueError(f"--calibration-frames {frames}: give 0 (calibrate on the validation frames) or at most "
                         f"half of the {len(dataset)} frames it is taken from")
    return held_out_split(dataset, frames / len(dataset), "tail")


def _hold_segments(members: np.ndarray, fraction: float, held: np.ndarray, guard: np.ndarray) -> None:
    """Mark about ``fraction`` of one sequence's frames ``members`` (in recording order) held, as evenly
    spread runs, and the frames beside each run, as many as the run has on either side, guarded; a
    sequence too short to keep at least half of its frames for training that way gives nothing."""
    count = int(round(len(members) * fraction))
    runs = min(SEGMENTS_PER_SEQUENCE, count)
    if runs == 0:
        return
    length = max(1, count // runs)
    if runs * length * 3 > len(members) / 2:
        return
    for k in range(runs):
        start = int(round((k + 0.5) * len(members) / runs - length / 2))
        held[members[start:start + length]] = True
        guard[members[max(0, start - length):start]] = True
        guard[members[start + length:start + 2 * length]] = True


def read_rgb(path) -> np.ndarray:
    """Read an image file as RGB uint8, with an error naming the file when it cannot be read."""
    import cv2

    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise FileNotFoundError(f"cannot read image {path}")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
