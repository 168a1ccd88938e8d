"""--roll-augment: the rolled crop and its rolled label agree with a rendering of the rolled camera."""
import cv2
import numpy as np
import pytest
import torch

from eposenet_core import geometry
from eposenet_core.data.datasets.synthetic import SyntheticDataset
from eposenet_core.runtime.preprocessing import Preprocessing
from eposenet_core.data.training_frames import TrainingFrames
from eposenet_core.data.roll_augmentation import rolled_crop
from eposenet_core.data.synthetic_scene import SyntheticSpec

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


@pytest.mark.parametrize("top,left", [(7, 19), (30, 0), (0, 25)])
def test_an_offset_crop_rolls_about_its_own_centre(top, left):
    """rolled_crop of a square at (top, left) equals rolling that square cut out first, wherever the cut-out
    has pixels; a wrong sign of the offset correction shifts it by twice the offset."""
    image = np.random.default_rng(top + left).integers(0, 256, size=(96, 128, 3), dtype=np.uint8)
    image = cv2.GaussianBlur(image, (7, 7), 2.0)  # smooth, so one pixel of interpolation is a small change
    size = 65
    got = rolled_crop(image, top, left, size, 30.0).astype(np.float64)
    cut = image[top:top + size, left:left + size]
    expected = rolled_crop(cut, 0, 0, size, 30.0).astype(np.float64)
    covered = rolled_crop(np.full((size, size), 255, np.uint8), 0, 0, size, 30.0) == 255
    assert np.abs(got - expected)[covered].max() <= 1
    # the check can fail: the same crop rotated about a point shifted by twice the offset
    shifted = rolled_crop(image, 0, 0, size, 30.0).astype(np.float64)
    assert np.abs(shifted - expected)[covered].mean() > 5


def test_roll_augment_reaches_the_training_frames_from_the_command_line(tmp_path):
    from eposenet_core.commands.train import load_splits, parse_run_args, validate_args
    from eposenet_core.training.distributed import DistContext
    from eposenet_core.training.run_state import checkpoint_payload
    from eposenet_core.training.trainer import Trainer

    args = parse_run_args(["--synthetic-size", "40", "24", "--train-frames", "24", "--image-size", "24",
                           "--crop-size", "17", "--width", "0.125", "--mlp-dims", "8", "8",
                           "--roll-augment", "30", "--out", str(tmp_path), "--head", "equivariant"])
    validate_args(args)
    trainer = Trainer(args, tmp_path, load_splits(args), DistContext.from_environment())
    assert trainer.train_frames.roll_deg == 30.0 and checkpoint_payload(trainer)["args"]["roll_augment"] == 30.0
    with pytest.raises(ValueError, match="--roll-augment"):
        validate_args(parse_run_args(["--roll-augment", "200", "--out", str(tmp_path)]))
