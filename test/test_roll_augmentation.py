"""--roll-augment: the rolled crop and its rolled label agree with a rendering of the rolled camera."""
import numpy as np
import pytest
import torch

from eposenet_core import geometry
from eposenet_core.datasets.synthetic import SyntheticDataset
from eposenet_core.preprocessing import Preprocessing
from eposenet_core.training_frames import TrainingFrames
from eposenet_core.roll_augmentation import rolled_crop
from eposenet_core.synthetic_scene import SyntheticSpec

SIDE = 129
SPEC = SyntheticSpec(seed=2, width=SIDE, height=SIDE, train_frames=6, train_roll_deg=0.0)


def augmented_and_rendered(index: int, seed: int):
    """The augmented sample of a frame, renderings of its label and of the opposite roll, and the mask."""
    dataset = SyntheticDataset(SPEC, "train")
    frames = TrainingFrames(dataset, Preprocessing(SIDE, SIDE), random_crop=True, roll_deg=180.0)
    frames.crop_seed = seed
    image, position, quaternion = frames[index]
    image = (image.permute(1, 2, 0).numpy() * 255).astype(np.float64)
    rotation = geometry.quaternion_to_matrix(quaternion.double().numpy())
    rendered = dataset.scene.render(SPEC.intrinsics, position.double().numpy(), rotation).astype(np.float64)
    # the roll the label applied, undone twice: the camera rolled the other way
    base = geometry.quaternion_to_matrix(dataset.quaternions[index])
    opposite = base @ (base.T @ rotation).T
    mirrored = dataset.scene.render(SPEC.intrinsics, position.double().numpy(), opposite).astype(np.float64)
    angle = np.degrees(np.arctan2((base.T @ rotation)[1, 0], (base.T @ rotation)[0, 0]))
    covered = rolled_crop(np.full((SIDE, SIDE), 255, np.uint8), 0, 0, SIDE, angle) == 255
    return image, rendered, mirrored, covered, angle


@pytest.mark.parametrize("index,seed", [(0, 1), (3, 3), (5, 7)])
def test_rolled_crop_matches_the_rolled_camera(index, seed):
    image, rendered, mirrored, covered, angle = augmented_and_rendered(index, seed)
    assert 5 < abs(angle) < 175, "pick a seed whose roll is far from 0 and 180 degrees"
    assert covered.mean() > 0.5
    error = np.median(np.abs(image - rendered)[covered])
    wrong_way = np.median(np.abs(image - mirrored)[covered])
    print(f"roll {angle:.1f} deg: median |augmented - rendered| {error:.1f}, rolled the other way {wrong_way:.1f}")
    assert error < 6
    assert wrong_way > 4 * error + 10


def test_roll_is_drawn_within_the_range_and_repeats_per_seed():
    dataset = SyntheticDataset(SPEC, "train")
    frames = TrainingFrames(dataset, Preprocessing(SIDE, SIDE), random_crop=True, roll_deg=20.0)
    angles = []
    for seed in range(6):
        frames.crop_seed = seed
        _, _, q = frames[1]
        relative = geometry.quaternion_to_matrix(dataset.quaternions[1]).T @ geometry.quaternion_to_matrix(q.numpy())
        angles.append(np.degrees(np.arctan2(relative[1, 0], relative[0, 0])))
        assert abs(relative[2, 2] - 1) < 1e-5  # a roll about the optical axis only
    assert max(abs(a) for a in angles) <= 20.0 + 1e-3 and np.std(angles) > 2
    frames.crop_seed = 0
    first = frames[1]
    assert torch.equal(first[0], frames[1][0]) and torch.equal(first[2], frames[1][2])


def test_roll_augmentation_is_refused_for_centre_crops():
    with pytest.raises(ValueError, match="random training crops"):
        TrainingFrames(SyntheticDataset(SPEC, "train"), Preprocessing(SIDE, SIDE), random_crop=False, roll_deg=10.0)
