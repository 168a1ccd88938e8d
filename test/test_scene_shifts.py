"""Named shifts of the frames (lighting, occluders, blur): deterministic, poses untouched, each what it says."""
import cv2
import numpy as np
import pytest

from eposenet_core.data.datasets.synthetic import SyntheticDataset
from eposenet_core.data.scene_shifts import SHIFTS, ShiftedDataset
from eposenet_core.data.synthetic_scene import SyntheticSpec

SPEC = SyntheticSpec(width=64, height=48, train_frames=8, test_frames=4)


@pytest.fixture(scope="module")
def clean():
    return SyntheticDataset(SPEC, "test")


def sharpness(rgb: np.ndarray) -> float:
    return float(cv2.Laplacian(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY), cv2.CV_64F).var())


@pytest.mark.parametrize("shift", sorted(SHIFTS))
def test_a_shift_changes_every_image_the_same_way_each_time_and_keeps_the_poses(clean, shift):
    shifted = ShiftedDataset(clean, shift)
    assert np.array_equal(shifted.positions, clean.positions)
    assert np.array_equal(shifted.quaternions, clean.quaternions)
    for index in range(len(clean)):
        image = shifted.load_image(index)
        assert image.shape == clean.load_image(index).shape and image.dtype == np.uint8
        assert np.array_equal(image, shifted.load_image(index))  # seeded by the frame: the same every load
        assert np.abs(image.astype(int) - clean.load_image(index)).mean() > 2  # and not the clean frame
    assert [np.array_equal(a, b) for a, b in zip(shifted.iter_images(), map(shifted.load_image, range(4)))] == \
        [True] * 4
    assert shifted.summary()["shift"] == shift


def test_each_shift_is_what_its_name_says(clean):
    images = [clean.load_image(i) for i in range(len(clean))]
    darker = [ShiftedDataset(clean, "lighting").load_image(i).mean() / images[i].mean() for i in range(4)]
    assert all(0.3 < ratio < 0.85 for ratio in darker)
    blurred = [sharpness(ShiftedDataset(clean, "blur").load_image(i)) / sharpness(images[i]) for i in range(4)]
    assert all(ratio < 0.5 for ratio in blurred)
    covered = [(ShiftedDataset(clean, "occluders").load_image(i) != images[i]).any(axis=2).mean() for i in range(4)]
    assert all(0.03 < share < 0.6 for share in covered)
    with pytest.raises(ValueError, match="unknown shift 'fog'"):
        ShiftedDataset(clean, "fog")
