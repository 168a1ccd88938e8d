"""Pose heads on the spatially pooled backbone features: the paper's MLP and a roll-equivariant head.

Both output world-unit positions (de-standardised with stored statistics) and
unit (w, x, y, z) quaternions with w >= 0 and, built with ``uncertainty``, a
third output: per-frame log-scales [B, 2] (the paper's s_t, s_q predicted per
image, see :mod:`eposenet_core.runtime.uncertainty`). Both are plain torch, so they
survive ``EPoseNet.export()`` and TorchScript unchanged.

The equivariant head (docs/model.md, "Heads"): pooled regular fields are Fourier
transformed over their N orientation channels; rotating the image by k
steps of 360/N degrees multiplies frequency m by exp(-2 pi i m k / N). The
phase ``theta`` of a learned complex combination of the frequency-1
coefficients therefore turns with the image, and the coefficients rotated
back by ``theta`` are invariant. Position and a base orientation ``R0`` come
from the invariant part only; the orientation is ``R0 @ Rz(-theta)`` (the
sign that makes ``torch.rot90(x, 1, dims=(2, 3))`` a camera roll of +90 deg,
pinned by the renderer test). A constant offset of the roll angle needs no
parameter of its own: ``R0`` absorbs it, since ``R0 Rz(a + b) = (R0 Rz(b)) Rz(a)``.
"""
from __future__ import annotations

import math
from typing import Sequence, Tuple, Union

import torch

HeadOutput = Union[Tuple[torch.Tensor, torch.Tensor], Tuple[torch.Tensor, torch.Tensor, torch.Tensor]]
# (position, quaternion, embedding z, retrieval descriptor, roll phase): what a head computes from features
Regression = Tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]

HEADS = ("mlp", "equivariant")


def lifting_mlp(in_features: int, dims: Sequence[int]) -> Tuple[torch.nn.Sequential, int]:
    """Linear+ReLU layers lifting ``in_features`` through ``dims``; returns the module and its output width."""
    layers = []
    width = in_features
    for dim in dims:
        layers += [torch.nn.Linear(width, dim), torch.nn.ReLU(inplace=True)]
        width = dim
    return torch.nn.Sequential(*layers), width


def canonical_unit_quaternion(q: torch.Tensor) -> torch.Tensor:
    """Normalise (w, x, y, z) quaternions [B, 4] and flip them into the w >= 0 hemisphere."""
    q = torch.nn.functional.normalize(q, dim=1, eps=1e-8)
    return torch.where(q[:, :1] < 0, -q, q)


def compose_with_roll(q: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    """Quaternions of ``R(q) @ Rz(angle)``: a camera rolled by ``angle`` (radians) about its optical axis."""
    c, s = torch.cos(0.5 * angle), torch.sin(0.5 * angle)
    w, x, y, z = q.unbind(dim=1)
    return torch.stack([w * c - z * s, x * c + y * s, y * c - x * s, z * c + w * s], dim=1)


class PoseOutput(torch.nn.Module):
    """Position statistics shared by the heads: the regressors predict standardised positions."""

    def __init__(self):
        super().__init__()
        self.register_buffer("position_mean", torch.zeros(3))
        self.register_buffer("position_scale", torch.ones(3))

    def world_position(self, standardised: torch.Tensor) -> torch.Tensor:
        return standardised * self.position_scale + self.position_mean

    def add_regressors(self, width: int, uncertainty: bool = False) -> None:
        """Linear position (3) and orientation (4) regressors, the orientation starting near the identity
        rotation so early training is well conditioned; with ``uncertainty``, log-scales (2) too."""
        self.position = torch.nn.Linear(width, 3)
        self.orientation = torch.nn.Linear(width, 4)
        self.uncertainty = uncertainty
        # TorchScript needs the attribute either way; without uncertainty it is an empty module
        self.log_scale = torch.nn.Linear(width, 2) if uncertainty else torch.nn.Identity()
        with torch.no_grad():
            self.orientation.bias.copy_(torch.tensor([1.0, 0.0, 0.0, 0.0]))
            if isinstance(self.log_scale, torch.nn.Linear):
                # small per-frame deviations at first around the trainer's initial (s_t, s_q), which it sets
                # with initial_log_scales
                self.log_scale.weight.mul_(0.01)
                self.log_scale.bias.zero_()

    def initial_log_scales(self, s_t: float, s_q: float) -> None:
        """Start the per-frame log-scales (models with uncertainty) at the trainer's ``--s-t`` and ``--s-q``."""
        if isinstance(self.log_scale, torch.nn.Linear):
            with torch.no_grad():
                self.log_scale.bias.copy_(torch.tensor([float(s_t), float(s_q)]))

    def outputs(self, z: torch.Tensor, position: torch.Tensor, quaternion: torch.Tensor) -> HeadOutput:
        """(position, quaternion) or, with uncertainty, (position, quaternion, log-scales from ``z``)."""
        if self.uncertainty:
            return position, quaternion, self.log_scale(z)
        return position, quaternion


class MLPHead(PoseOutput):
    """The paper's head: lifting MLP on all pooled channels, then linear position and orientation regressors.

    It mixes each field's orientation channels freely, so its pose is not roll-equivariant.
    """

    def __init__(self, in_features: int, mlp_dims: Sequence[int], uncertainty: bool = False):
        super().__init__()
        self.embedding, width = lifting_mlp(in_features, mlp_dims)
        self.add_regressors(width, uncertainty)

    def regress(self, features: torch.Tensor) -> Regression:
        """Pose, embedding and the retrieval descriptor: the pooled features themselves, with no roll phase
        (this head does not follow the roll, so its descriptor does not either)."""
        z = self.embedding(features)
        phase = torch.zeros(features.shape[0], dtype=features.dtype, device=features.device)
        return (self.world_position(self.position(z)), canonical_unit_quaternion(self.orientation(z)), z,
                features, phase)

    def forward(self, features: torch.Tensor) -> HeadOutput:
        position, quaternion, z, _, _ = self.regress(features)
        return self.outputs(z, position, quaternion)


class EquivariantHead(PoseOutput):
    """Roll-equivariant head on ``fields`` regular C_N fields (pooled features [B, fields * N], N >= 2).

    Rotating the input image by a multiple of 360/N degrees leaves the position
    unchanged and rolls the orientation by the same angle about the optical axis.

    ``phase_jitter`` (rad, 0: off; set by the trainer from ``--phase-jitter``) adds a random angle within
    +/- it to the roll phase of every training frame, in the rotation back and in the roll of the
    orientation alike: the MLP then sees the invariant vector turned as a rolled camera's would be and must
    answer the same position, so a phase a few degrees off at test time does not move the position
    (docs/model.md#phase-jitter). Evaluation and export never jitter.
    """

    def __init__(self, fields: int, group_order: int, mlp_dims: Sequence[int], uncertainty: bool = False):
        super().__init__()
        if group_order < 2:
            raise ValueError("the equivariant head needs group order N >= 2 (N=1 has no rotation to follow)")
        self.fields = fields
        self.group_order = group_order
        self.phase_jitter = 0.0
        frequencies = torch.arange(group_order // 2 + 1, dtype=torch.float64)
        channel = torch.arange(group_order, dtype=torch.float64)
        angle = 2.0 * math.pi * channel[:, None] * frequencies[None, :] / group_order
        # c_m = sum_j f_j exp(-2 pi i m j / N), as real and imaginary parts: a fixed linear map.
        self.register_buffer("dft_real", torch.cos(angle).float())
        self.register_buffer("dft_imag", (-torch.sin(angle)).float())
        self.register_buffer("frequencies", frequencies.float())
        # Complex weights of the frequency-1 combination whose phase follows the image rotation.
        weights = torch.zeros(fields, 2)
        weights[:, 0] = 1.0 / math.sqrt(fields)
        self.phase_weights = torch.nn.Parameter(weights)
        invariant = fields * (2 * len(frequencies) - 1)
        self.embedding, width = lifting_mlp(invariant, mlp_dims)
        self.add_regressors(width, uncertainty)  # the log-scales come from invariant features: roll-invariant

    def roll_phase(self, real: torch.Tensor, imag: torch.Tensor) -> torch.Tensor:
        """Phase [B] of the learned combination of frequency-1 coefficients; it turns with the image."""
        a, b = self.phase_weights[:, 0], self.phase_weights[:, 1]
        z_real = (real[:, :, 1] * a - imag[:, :, 1] * b).sum(dim=1)
        z_imag = (real[:, :, 1] * b + imag[:, :, 1] * a).sum(dim=1)
        # an all-zero combination (a blank frame) has no phase: call it 0, with a zero gradient, not NaN
        defined = z_real * z_real + z_imag * z_imag > 1e-20
        return torch.atan2(torch.where(defined, z_imag, torch.zeros_like(z_imag)),
                           torch.where(defined, z_real, torch.ones_like(z_real)))

    def regress(self, features: torch.Tensor) -> Regression:
        """Pose, embedding, the roll-invariant vector (the retrieval descriptor) and the roll phase theta."""
        fields = features.reshape(features.shape[0], self.fields, self.group_order)
        real = fields @ self.dft_real
        imag = fields @ self.dft_imag
        theta = self.roll_phase(real, imag)
        if self.training and self.phase_jitter > 0:
            theta = theta + self.phase_jitter * (2.0 * torch.rand_like(theta) - 1.0)
        # Rotate every frequency back by m * theta: exactly invariant under the group's rotations.
        turn = theta[:, None, None] * self.frequencies
        cos, sin = torch.cos(turn), torch.sin(turn)
        inv_real = real * cos + imag * sin
        inv_imag = imag * cos - real * sin
        invariant = torch.cat([inv_real.flatten(1), inv_imag[:, :, 1:].flatten(1)], dim=1)
        z = self.embedding(invariant)
        base = torch.nn.functional.normalize(self.orientation(z), dim=1, eps=1e-8)
        orientation = canonical_unit_quaternion(compose_with_roll(base, -theta))
        return self.world_position(self.position(z)), orientation, z, invariant, theta

    def forward(self, features: torch.Tensor) -> HeadOutput:
        position, quaternion, z, _, _ = self.regress(features)
        return self.outputs(z, position, quaternion)


def build_head(kind: str, fields: int, group_order: int, mlp_dims: Sequence[int],
               uncertainty: bool = False) -> PoseOutput:
    """The head named ``kind`` ('mlp' or 'equivariant') for ``fields`` regular fields of C_N."""
    if kind == "mlp":
        return MLPHead(fields * group_order, mlp_dims, uncertainty)
    if kind == "equivariant":
        return EquivariantHead(fields, group_order, mlp_dims, uncertainty)
    raise ValueError(f"unknown head '{kind}' (choose from {', '.join(HEADS)})")
