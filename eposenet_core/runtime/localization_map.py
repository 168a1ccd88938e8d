"""The localization map: keyframes of the training data with local features and their 3-D points in the
map frame, what the geometric pose matches a frame against (docs/geometric.md, "The map file").

The file is a numpy ``.npz`` archive of plain arrays and one JSON string, read with ``allow_pickle=False``,
so loading it runs no code. It lies beside the model file (``model.onnx`` -> ``model.map.npz``) and is
versioned by ``MAP_FORMAT``; a malformed file is refused with one line (MapError). numpy only.
"""
from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Dict, Optional, Tuple

import numpy as np

from .intrinsics import CameraIntrinsics
from .local_features import DESCRIPTOR_BYTES, DETECTOR, OPENCV_CONTRAST
from .uncertainty import CovarianceFit

# 2 adds the keyframes' thumbnails (candidates beside the retrieval's); 3 the calibration's inlier cap, whose
# factors a reader without the cap would apply to uncapped sigma (too small); 1 and 2 are still read
MAP_FORMAT = 3
READABLE_FORMATS = (1, 2, MAP_FORMAT)
MAP_SUFFIX = ".map.npz"
_ARRAYS = {  # name: (dtype kind, trailing shape)
    "keyframe_frames": ("i", ()), "keyframe_positions": ("f", (3,)), "keyframe_quaternions": ("f", (4,)),
    "frame_keyframes": ("i", ()), "frame_positions": ("f", (3,)), "feature_offsets": ("i", ()),
    "keypoints": ("f", (2,)), "points": ("f", (3,)), "descriptors": ("u", (DESCRIPTOR_BYTES,))}


def _positive(values: Any, keys: Tuple) -> bool:
    """Whether ``values`` is a mapping with a positive number (or infinity) under each of ``keys``."""
    try:
        return isinstance(values, dict) and all(float(values[k]) > 0 for k in keys)
    except (KeyError, TypeError, ValueError):
        return False


class MapError(ValueError):
    """A map file that cannot be used: missing, malformed, of another format or another model's."""


def map_path_for(model_path: Path) -> Path:
    """Where the map of a model file lies: beside it, its suffix replaced (model.onnx -> model.map.npz)."""
    return Path(model_path).with_suffix(MAP_SUFFIX)


@dataclass
class LocalizationMap:
    """Keyframes (their indices among the retrieval database's frames, their poses), each database frame's
    nearest keyframe and position (what ties the map to its model's database), and per keyframe its features
    (``feature_offsets`` delimit them): keypoints [px, OpenCV convention], 3-D points in the map frame, SIFT
    descriptors. ``metadata`` holds the mapping camera's
    intrinsics, the detector, the keyframe spacing and the geometric pose's calibration."""

    keyframe_frames: np.ndarray
    keyframe_positions: np.ndarray
    keyframe_quaternions: np.ndarray
    frame_keyframes: np.ndarray
    frame_positions: np.ndarray
    feature_offsets: np.ndarray
    keypoints: np.ndarray
    points: np.ndarray
    descriptors: np.ndarray
    metadata: Dict[str, Any] = field(default_factory=dict)
    keyframe_thumbnails: Optional[np.ndarray] = None  # [K, D] float32, frame_thumbnails'; None in format 1

    def __post_init__(self) -> None:
        self.validate()

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return CameraIntrinsics.from_list(self.metadata["intrinsics"])

    @property
    def contrast(self) -> float:
        """The SIFT contrast threshold the map's features were detected with, and a frame's are."""
        return float(self.metadata.get("contrast", OPENCV_CONTRAST))

    def __len__(self) -> int:
        return len(self.keyframe_frames)

    def features(self, keyframe: int) -> Tuple[np.ndarray, np.ndarray]:
        """(3-D points [n, 3], descriptors [n, 128]) of one keyframe."""
        start, stop = self.feature_offsets[keyframe], self.feature_offsets[keyframe + 1]
        return self.points[start:stop], self.descriptors[start:stop]

    def validate(self) -> None:
        """Raise MapError unless the arrays fit together (shapes, types, indices, finite points)."""
        for name, (kind, trailing) in _ARRAYS.items():
            value = getattr(self, name)
            if not isinstance(value, np.ndarray) or value.dtype.kind != kind or value.shape[1:] != trailing:
                raise MapError(f"map array '{name}' should be {kind}-typed of shape [n, {trailing}], not "
                               f"{getattr(value, 'dtype', type(value))} {getattr(value, 'shape', '')}")
        keyframes, features = len(self.keyframe_frames), len(self.points)
        offsets = self.feature_offsets
        if (len(offsets) != keyframes + 1 or offsets[0] != 0 or offsets[-1] != features
                or np.any(np.diff(offsets) < 0)):
            raise MapError("map feature offsets do not delimit its features keyframe by keyframe")
        if not (len(self.keyframe_positions) == len(self.keyframe_quaternions) == keyframes
                and len(self.keypoints) == len(self.descriptors) == features):
            raise MapError("map arrays disagree on the number of keyframes or features")
        if keyframes == 0:
            raise MapError("the map has no keyframes")
        if len(self.frame_positions) != len(self.frame_keyframes):
            raise MapError("map arrays disagree on the number of database frames")
        if self.frame_keyframes.min(initial=0) < 0 or self.frame_keyframes.max(initial=0) >= keyframes:
            raise MapError("the map's frame-to-keyframe table points past its keyframes")
        if not np.all(np.isfinite(self.points)) or not np.all(np.isfinite(self.keyframe_positions)):
            raise MapError("the map holds non-finite points or poses")
        if self.metadata.get("format") not in READABLE_FORMATS:
            raise MapError(f"map format {self.metadata.get('format')}; this version reads formats "
                           f"{', '.join(map(str, READABLE_FORMATS))}")
        thumbs = self.keyframe_thumbnails
        if (self.metadata["format"] >= 2) != (thumbs is not None):
            raise MapError(f"a map of format {self.metadata['format']} "
                           + ("holds its keyframes' thumbnails" if thumbs is None else "holds no thumbnails"))
        if thumbs is not None and (not isinstance(thumbs, np.ndarray) or thumbs.dtype.kind != "f" or thumbs.ndim != 2
                                   or len(thumbs) != keyframes or not np.all(np.isfinite(thumbs))):
            raise MapError(f"map array 'keyframe_thumbnails' should be finite floats [{keyframes}, D], not "
                           f"{getattr(thumbs, 'dtype', type(thumbs))} {getattr(thumbs, 'shape', '')}")
        if "contrast" in self.metadata and not _positive(self.metadata, ("contrast",)):
            raise MapError(f"the map's SIFT contrast threshold {self.metadata['contrast']} is not a positive number")
        if self.metadata.get("detector") != DETECTOR:
            raise MapError(f"map features from '{self.metadata.get('detector')}'; this version matches {DETECTOR}")
        try:
            self.intrinsics
        except (KeyError, TypeError, ValueError) as exc:
            raise MapError(f"the map's intrinsics are unusable: {exc}") from None
        calibration, limits = self.metadata.get("calibration"), self.metadata.get("prior_limits")
        if calibration is not None and not _positive(calibration, ("position", "orientation")):
            raise MapError(f"the map's calibration {calibration} lacks finite positive factors")
        # format 3's factors are fitted on capped sigma: without its cap they would be applied to smaller sigma
        if calibration is not None and self.metadata["format"] >= 3 and not _positive(calibration, ("inlier_cap",)):
            raise MapError(f"the map's calibration inlier cap {calibration.get('inlier_cap')} is not a positive "
                           "number (a map of format 3 states one)")
        if calibration is not None and "covariance" in calibration:
            try:
                CovarianceFit.from_dict(calibration["covariance"])
            except ValueError as exc:
                raise MapError(f"the map's calibration carries a {exc}") from None
        if limits is not None and not _positive(dict(enumerate(limits)) if isinstance(limits, list) else None, (0, 1)):
            raise MapError(f"the map's prior limits {limits} are not two positive numbers [m, deg]")

    def written_format(self) -> int:
        """The oldest format that holds what this map does (3 with a calibration's inlier cap, 2 with thumbnails,
        else 1), so that a node of an older version reads a map that needs nothing newer, as the retrieval
        data's format is chosen."""
        calibration = self.metadata.get("calibration")
        if calibration is not None and _positive(calibration, ("inlier_cap",)):
            return MAP_FORMAT
        return 1 if self.keyframe_thumbnails is None else 2

    def save(self, path: Path) -> None:
        """Write the map to ``path`` (:meth:`load` reads it), in :meth:`written_format`; MapError, before anything
        is written, for a map that format cannot hold (a calibration's inlier cap without thumbnails)."""
        path = Path(path)
        metadata = {**self.metadata, "format": self.written_format()}
        replace(self, metadata=metadata)  # checked as load() will check it
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "wb") as stream:
            thumbs = {} if self.keyframe_thumbnails is None else {"keyframe_thumbnails": self.keyframe_thumbnails}
            np.savez_compressed(stream, metadata=np.array(json.dumps(metadata)),
                                **{name: getattr(self, name) for name in _ARRAYS}, **thumbs)

    @classmethod
    def load(cls, path: Path) -> "LocalizationMap":
        """The map in ``path``; MapError (one line) when it is missing, malformed or of another format."""
        try:
            with np.load(Path(path), allow_pickle=False) as archive:
                arrays = {name: archive[name] for name in _ARRAYS}
                if "keyframe_thumbnails" in archive.files:
                    arrays["keyframe_thumbnails"] = archive["keyframe_thumbnails"]
                metadata = json.loads(str(archive["metadata"]))
        except FileNotFoundError:
            raise MapError(f"{path}: no such map file") from None
        except (KeyError, OSError, ValueError, zipfile.BadZipFile, json.JSONDecodeError) as exc:
            raise MapError(f"{path}: not a localization map ({str(exc).splitlines()[0][:160]})") from None
        if not isinstance(metadata, dict):
            raise MapError(f"{path}: the map's metadata is not an object")
        try:
            return cls(**arrays, metadata=metadata)
        except MapError as exc:
            raise MapError(f"{path}: {exc}") from None
