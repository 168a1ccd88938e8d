"""--colour-jitter: each factor does what its name says, the label stays, a seeded sample repeats."""
import numpy as np
import pytest
import torch

from eposenet_core.data import photometric
from eposenet_core.data.datasets.synthetic import SyntheticDataset
from eposenet_core.data.photometric import jitter_colours
from eposenet_core.data.synthetic_scene import SyntheticSpec
from eposenet_core.data.training_frames import TrainingFrames
from eposenet_core.runtime.preprocessing import Preprocessing

SPEC = SyntheticSpec(seed=3, width=48, height=36, train_frames=4)


def colourful(seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(40, 216, size=(16, 16, 3), dtype=np.uint8)


def fixed_draws(monkeypatch, draws):
    """Make the generator's four uniform draws (brightness, contrast, saturation, hue) ``draws`` in [-1, 1]."""
    monkeypatch.setattr(photometric, "_uniform_draws", lambda generator: np.asarray(draws, dtype=np.float32))


def luma(image: np.ndarray) -> np.ndarray:
    return image.astype(np.float64) @ np.array([0.299, 0.587, 0.114])


def test_brightness_scales_every_channel(monkeypatch):
    fixed_draws(monkeypatch, [1.0, 0.0, 0.0, 0.0])  # brightness 1 + s, the rest unchanged
    image = colourful()
    out = jitter_colours(image, 0.2, torch.Generator())
    assert np.abs(out.astype(float) - np.clip(image * 1.2, 0, 255)).max() <= 1


def test_zero_saturation_is_grey_and_hue_keeps_luma(monkeypatch):
    image = colourful()
    fixed_draws(monkeypatch, [0.0, 0.0, -1.0, 0.0])  # saturation 1 - 1 = 0
    grey = jitter_colours(image, 1.0, torch.Generator()).astype(float)
    assert np.abs(grey - grey.mean(axis=2, keepdims=True)).max() <= 1
    assert np.abs(grey[..., 0] - luma(image)).max() <= 1
    fixed_draws(monkeypatch, [0.0, 0.0, 0.0, 1.0])  # hue turned by 90 deg: other colours, the same luma
    turned = jitter_colours(image, 1.0, torch.Generator())
    assert np.abs(luma(turned) - luma(image)).mean() < 2
    assert np.abs(turned.astype(float) - image).mean() > 10


def test_contrast_spreads_about_the_mean_grey(monkeypatch):
    fixed_draws(monkeypatch, [0.0, -1.0, 0.0, 0.0])  # contrast 1 - 0.5
    image = colourful()
    out = jitter_colours(image, 0.5, torch.Generator()).astype(float)
    assert abs(out.mean() - image.mean()) < 2
    assert out.std() == pytest.approx(image.std() * 0.5, rel=0.05)


def test_strength_outside_its_range_is_refused():
    with pytest.raises(ValueError, match="strength"):
        jitter_colours(colourful(), 1.5, torch.Generator())


def test_jittered_samples_repeat_per_seed_and_keep_their_labels():
    dataset = SyntheticDataset(SPEC, "train")
    plain = TrainingFrames(dataset, Preprocessing(36, 33), random_crop=True)
    jittered = TrainingFrames(dataset, Preprocessing(36, 33), random_crop=True, colour_jitter=0.4)
    means = []
    for seed in range(8):
        plain.crop_seed = jittered.crop_seed = seed
        image, position, quaternion = jittered[2]
        reference = plain[2]
        assert torch.equal(position, reference[1]) and torch.equal(quaternion, reference[2])
        assert torch.equal(image, jittered[2][0])
        means.append(float(image.mean() - reference[0].mean()))
    assert np.std(means) > 0.02  # brightness moves from seed to seed; without jitter it could not
    with pytest.raises(ValueError, match="random training crops"):
        TrainingFrames(dataset, Preprocessing(36, 33), random_crop=False, colour_jitter=0.4)


def test_colour_jitter_reaches_the_training_frames_from_the_command_line(tmp_path):
    from eposenet_core.commands.train import load_splits, parse_run_args, validate_args
    from eposenet_core.training.distributed import DistContext
    from eposenet_core.training.run_state import checkpoint_payload
    from eposenet_core.training.trainer import Trainer

    args = parse_run_args(["--synthetic-size", "40", "24", "--train-frames", "24", "--image-size", "24",
                           "--crop-size", "17", "--width", "0.125", "--mlp-dims", "8", "8",
                           "--colour-jitter", "0.3", "--out", str(tmp_path)])
    validate_args(args)
    trainer = Trainer(args, tmp_path, load_splits(args), DistContext.from_environment())
    assert trainer.train_frames.colour_jitter == 0.3
    assert checkpoint_payload(trainer)["args"]["colour_jitter"] == 0.3
    with pytest.raises(ValueError, match="--colour-jitter"):
        validate_args(parse_run_args(["--colour-jitter", "2", "--out", str(tmp_path)]))
