"""The benchmarks' orientation error vectors: a roll about the camera's optical axis is a roll in the camera
frame, and the map frame sees the same error about another axis."""
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "bench"))

from error_vectors import camera_frame_errors, map_frame_errors  # noqa: E402

from eposenet_core import geometry  # noqa: E402

TRUTH = geometry.quaternion_from_axis_angle(np.array([1.0, 2.0, 0.5]), 1.1)[None]
ROLL = geometry.quaternion_from_axis_angle(np.array([0.0, 0.0, 1.0]), 0.3)[None]


def test_a_camera_roll_is_a_z_error_in_the_camera_frame_only():
    rolled = geometry.quaternion_multiply(TRUTH, ROLL)  # R_true @ Rz(0.3): the camera rolled about its axis
    assert np.allclose(camera_frame_errors(rolled, TRUTH), [[0.0, 0.0, 0.3]])
    in_map = map_frame_errors(rolled, TRUTH)
    assert np.isclose(np.linalg.norm(in_map), 0.3)
    assert not np.allclose(in_map, [[0.0, 0.0, 0.3]])  # the map frame sees it about the camera's axis
    assert np.allclose(map_frame_errors(geometry.quaternion_multiply(ROLL, TRUTH), TRUTH), [[0.0, 0.0, 0.3]])
