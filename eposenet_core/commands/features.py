"""``eposenet-features MODEL IMAGE --out DIR``: look at the equivariance of a trained backbone.

Writes ``feature_maps.png``: feature maps of the image and of its 90-degree
rotation. For an N=8 model, the rotated image's map is the original map
rotated with each field's channels shifted by N/4; for N=1 it is not (pass
``--baseline`` with an N=1 checkpoint to show both). Writes
``orientation_field.png``: each location's dominant orientation, the phase of
the first circular harmonic over a field's N channels, drawn as arrows on the
image and on its rotation.
"""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import List, Optional, Tuple

import cv2
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from ..runtime.checkpoint import load_checkpoint  # noqa: E402
from .common import run_cli  # noqa: E402
from ..data.datasets.base import read_rgb  # noqa: E402
from ..models.epose_net import EPoseNet  # noqa: E402
from ..runtime.model_files import model_from_checkpoint  # noqa: E402


def square_input(rgb: np.ndarray, side: int) -> torch.Tensor:
    """Shorter side resized to ``side``, centre-cropped square, as a [1,3,side,side] tensor in [0,1]."""
    h, w = rgb.shape[:2]
    scale = side / min(h, w)
    resized = cv2.resize(rgb, (max(side, round(w * scale)), max(side, round(h * scale))), interpolation=cv2.INTER_AREA)
    top, left = (resized.shape[0] - side) // 2, (resized.shape[1] - side) // 2
    crop = resized[top:top + side, left:left + side]
    return torch.from_numpy(np.ascontiguousarray(crop)).permute(2, 0, 1).float().unsqueeze(0) / 255.0


@torch.no_grad()
def rotated_features(model: EPoseNet, x: torch.Tensor) -> Tuple[np.ndarray, np.ndarray]:
    """Backbone features [C,h,w] of x and of x rotated by 90 degrees."""
    model.eval()
    f = model.features(x).tensor[0].numpy()
    f_rot = model.features(torch.rot90(x, 1, dims=(2, 3))).tensor[0].numpy()
    return f, f_rot


def expected_rotation(f: np.ndarray, n: int) -> np.ndarray:
    """What an equivariant backbone gives for the rotated image: rot90 in space, channels shifted by N/4."""
    c, h, w = f.shape
    rotated = np.rot90(f, 1, axes=(1, 2)).reshape(c // n, n, w, h)
    return np.roll(rotated, n // 4, axis=1).reshape(c, w, h)


def relative_error(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / max(np.linalg.norm(a), 1e-12))


def dominant_orientation(f: np.ndarray, n: int) -> Tuple[np.ndarray, np.ndarray]:
    """Per location: angle (radians) and strength of the first circular harmonic summed over fields."""
    c, h, w = f.shape
    fields = f.reshape(c // n, n, h, w)
    phases = np.exp(2j * np.pi * np.arange(n) / n)[None, :, None, None]
    z = (fields * phases).sum(axis=(0, 1))
    return np.angle(z), np.abs(z)


def plot_feature_maps(path: Path, models: List[Tuple[str, EPoseNet]], x: torch.Tensor, channels: int) -> List[float]:
    """Rows per model: f(rot x), the equivariant prediction from f(x), and their difference."""
    fig, axes = plt.subplots(3 * len(models), channels + 1, figsize=(2.2 * (channels + 1), 6.4 * len(models)),
                             dpi=90, squeeze=False)
    image = x[0].permute(1, 2, 0).numpy()
    errors = []
    for m, (name, model) in enumerate(models):
        n = model.config.group_order
        f, f_rot = rotated_features(model, x)
        expected = expected_rotation(f, n)
        error = relative_error(f_rot, expected)
        errors.append(error)
        labels = ["f(rot x)", "from f(x): rotated, fields shifted", "difference"]
        shown = [np.rot90(image, 1, axes=(0, 1)), image, np.zeros_like(image)]
        for r, (maps, label) in enumerate(zip((f_rot, expected, np.abs(f_rot - expected)), labels)):
            row = 3 * m + r
            axes[row, 0].imshow(np.clip(shown[r], 0, 1))
            axes[row, 0].set_title(f"{name}: {label}" if r else f"{name} (N={n}), error {error:.1e}", fontsize=8)
            scale = np.abs(f_rot[:channels]).max() + 1e-9
            for k in range(channels):
                axes[row, k + 1].imshow(maps[k], cmap="magma", vmin=0, vmax=scale)
                axes[row, k + 1].set_title(f"channel {k}", fontsize=7)
        for ax in axes[3 * m:3 * m + 3].ravel():
            ax.set_axis_off()
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return errors


def plot_orientation_field(path: Path, model: EPoseNet, x: torch.Tensor) -> None:
    """Arrows of each location's dominant feature orientation, on the image and on its rotation."""
    n = model.config.group_order
    f, f_rot = rotated_features(model, x)
    fig, axes = plt.subplots(1, 2, figsize=(9, 4.6), dpi=100)
    side = x.shape[-1]
    views = ((axes[0], x[0], f, "image"),
             (axes[1], torch.rot90(x[0], 1, dims=(1, 2)), f_rot, "rotated by 90 degrees"))
    for ax, image, feats, title in views:
        angle, strength = dominant_orientation(feats, n)
        h, w = angle.shape
        ys, xs = (np.mgrid[0:h, 0:w] + 0.5) * side / np.array([h, w])[:, None, None]
        ax.imshow(image.permute(1, 2, 0).numpy())
        length = strength / (strength.max() + 1e-12)
        ax.quiver(xs, ys, np.cos(angle) * length, -np.sin(angle) * length, color="cyan", angles="xy",
                  scale_units="xy", scale=1.0 / (0.45 * side / max(h, w)), width=0.006)
        ax.set_title(f"N={n} dominant orientation, {title}", fontsize=9)
        ax.set_axis_off()
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def load_escnn_model(path: Path) -> EPoseNet:
    model, _ = model_from_checkpoint(load_checkpoint(path))
    return model


def main(argv: Optional[List[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog="eposenet-features", description=__doc__.split("\n\n")[0])
    parser.add_argument("model", type=Path, help="training checkpoint or run folder (escnn model, not an export)")
    parser.add_argument("image", type=Path, help="an image file")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--baseline", type=Path, help="a second checkpoint (an N=1 model) to compare with")
    parser.add_argument("--size", type=int, default=97, help="square input side; 1 mod 32 keeps rot90 exact")
    parser.add_argument("--channels", type=int, default=4, help="feature channels to show")
    args = parser.parse_args(argv)
    if args.size % 32 != 1:
        raise ValueError(f"--size must be 1 mod 32 (33, 65, 97, ...) for exact 90-degree equivariance, got {args.size}")
    x = square_input(read_rgb(args.image), args.size)
    models = [(args.model.name, load_escnn_model(args.model))]
    if args.baseline:
        models.append((args.baseline.name, load_escnn_model(args.baseline)))
    args.out.mkdir(parents=True, exist_ok=True)
    errors = plot_feature_maps(args.out / "feature_maps.png", models, x, args.channels)
    plot_orientation_field(args.out / "orientation_field.png", models[0][1], x)
    for (name, model), error in zip(models, errors):
        print(f"{name} (N={model.config.group_order}): relative error of the rot90 equivariance check {error:.2e}")
    print(f"wrote {args.out / 'feature_maps.png'} and {args.out / 'orientation_field.png'}")
    return 0


def cli(argv: Optional[List[str]] = None) -> int:
    return run_cli("eposenet-features", main, argv)


if __name__ == "__main__":
    raise SystemExit(cli())
