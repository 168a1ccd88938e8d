"""--colour-jitter and --light-jitter: each change does what its name says, the label stays, a seeded sample
repeats."""
import numpy as np
import pytest
import torch

from eposenet_core.data import photometric
from eposenet_core.data.datasets.synthetic import SyntheticDataset
from eposenet_core.data.photometric import jitter_colours, jitter_light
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


def linear_luma(image: np.ndarray) -> np.ndarray:
    return (image.astype(np.float64) / 255.0) ** photometric.DISPLAY_GAMMA @ np.array([0.299, 0.587, 0.114])


def test_light_jitter_shades_smoothly_tints_and_keeps_the_mean_level():
    flat = np.full((33, 33, 3), 120, dtype=np.uint8)
    lit = [jitter_light(flat, 0.5, torch.Generator().manual_seed(seed)).astype(float) for seed in range(6)]
    for image in lit:
        assert abs(linear_luma(image).mean() - linear_luma(flat).mean()) < 0.01  # auto-exposure's level
        assert np.ptp(image[..., 1]) > 10  # a flat wall is shaded across the crop
        for axis in (0, 1):
            assert np.abs(np.diff(image[..., 1], axis=axis)).max() <= 6  # smoothly: no edge of its own
    ratios = [image[..., 0].mean() / image[..., 2].mean() for image in lit]
    assert max(ratios) > 1.05 and min(ratios) < 0.95  # warmer and cooler light
    assert np.ptp(jitter_light(flat, 0.01, torch.Generator()).astype(float)) <= 2
    bright = np.full((33, 33, 3), 235, dtype=np.uint8)  # gains above 1 clip: exposure makes up for it
    for seed in range(6):
        lit_bright = jitter_light(bright, 1.0, torch.Generator().manual_seed(seed))
        assert abs(linear_luma(lit_bright).mean() - linear_luma(bright).mean()) < 0.03
    with pytest.raises(ValueError, match="light jitter strength"):
        jitter_light(flat, 0.0, torch.Generator())


def test_light_jitter_keeps_texture_edges():
    """A gain field multiplies the radiance: an edge stays where it was, its contrast scaled."""
    image = np.full((33, 33, 3), 60, dtype=np.uint8)
    image[:, 16:] = 180
    out = jitter_light(image, 0.5, torch.Generator().manual_seed(1)).astype(float)[..., 1]
    steps = np.abs(np.diff(out, axis=1))
    assert (steps.argmax(axis=1) == 15).all()
    assert np.ptp(steps.max(axis=1)) > 5  # its contrast follows the light down the edge


@pytest.mark.parametrize("option", ["colour_jitter", "light_jitter"])
def test_jittered_samples_repeat_per_seed_and_keep_their_labels(option):
    dataset = SyntheticDataset(SPEC, "train")
    plain = TrainingFrames(dataset, Preprocessing(36, 33), random_crop=True)
    jittered = TrainingFrames(dataset, Preprocessing(36, 33), random_crop=True, **{option: 0.4})
    gains = []
    for seed in range(8):
        plain.crop_seed = jittered.crop_seed = seed
        image, position, quaternion = jittered[2]
        reference = plain[2]
        assert torch.equal(position, reference[1]) and torch.equal(quaternion, reference[2])
        assert torch.equal(image, jittered[2][0])
        gains.append(((image + 0.05) / (reference[0] + 0.05)).numpy())
    assert np.std(gains, axis=0).mean() > 0.02  # each seed draws other factors; a fixed change would not
    with pytest.raises(ValueError, match="random training crops"):
        TrainingFrames(dataset, Preprocessing(36, 33), random_crop=False, **{option: 0.4})


def test_jitters_reach_the_training_frames_from_the_command_line(tmp_path):
    from eposenet_core.commands.train import load_splits, parse_run_args, validate_args
    from eposenet_core.training.distributed import DistContext
    from eposenet_core.training.run_state import checkpoint_payload
    from eposenet_core.training.trainer import Trainer

    args = parse_run_args(["--synthetic-size", "40", "24", "--train-frames", "24", "--image-size", "24",
                           "--crop-size", "17", "--width", "0.125", "--mlp-dims", "8", "8",
                           "--colour-jitter", "0.3", "--light-jitter", "0.5", "--out", str(tmp_path)])
    validate_args(args)
    trainer = Trainer(args, tmp_path, load_splits(args), DistContext.from_environment())
    assert (trainer.train_frames.colour_jitter, trainer.train_frames.light_jitter) == (0.3, 0.5)
    assert checkpoint_payload(trainer)["args"]["colour_jitter"] == 0.3
    assert checkpoint_payload(trainer)["args"]["light_jitter"] == 0.5
    for flag in ("--colour-jitter", "--light-jitter"):
        with pytest.raises(ValueError, match=flag):
            validate_args(parse_run_args([flag, "2", "--out", str(tmp_path)]))
