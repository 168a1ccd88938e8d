"""C_N-equivariant ResNet18 feature extractor built from escnn layers.

Channel-matched: a stage of C channels holds C/N regular fields, so the dense
network that ``export()`` yields has ResNet18's channel widths while the
trainable parameters shrink roughly N-fold. N=1 is the classical ResNet18
topology (the baseline of every comparison).
"""
from __future__ import annotations

from typing import Dict, List, Optional, Tuple

import torch
from escnn import gspaces
from escnn import nn as enn

from .basis_hashing import keep_basis_hashes

RESNET18_CHANNELS = (64, 128, 256, 512)
RESNET18_BLOCKS = (2, 2, 2, 2)
STEM_CHANNELS = 64
# 'resnet': ResNet18's 3x3 block convolutions with escnn's default basis; 'e2wrn': the choice of
# escnn's examples/e2wrn.py, 5x5 block convolutions for N > 4 (a 3x3 grid resolves 45-degree
# rotations poorly) and every filter basis with sigma=None and frequencies_cutoff 3r.
KERNELS = ("resnet", "e2wrn")


def conv_options(kernels: str, group_order: int) -> Tuple[int, Dict]:
    """(block kernel size, extra R2Conv arguments) of a kernel choice for C_N."""
    if kernels == "resnet":
        return 3, {}
    if kernels == "e2wrn":
        return (5 if group_order > 4 else 3), {"sigma": None, "frequencies_cutoff": lambda r: 3 * r}
    raise ValueError(f"unknown kernels '{kernels}' (choose from {', '.join(KERNELS)})")


def regular_fields(gspace: gspaces.GSpace2D, channels: int) -> enn.FieldType:
    """A field type of ``channels`` dense channels made of regular fields (at least one field)."""
    n = gspace.fibergroup.order()
    return enn.FieldType(gspace, max(1, round(channels / n)) * [gspace.regular_repr])


def scaled_channels(channels: int, width: float) -> int:
    """Channel count after applying the width multiplier (at least one)."""
    return max(1, int(round(channels * width)))


class DenseBasicBlock(torch.nn.Module):
    """Plain-torch ResNet basic block, the exported form of :class:`EquivariantBasicBlock`."""

    def __init__(self, conv1: torch.nn.Module, bn1: torch.nn.Module, conv2: torch.nn.Module,
                 bn2: torch.nn.Module, shortcut: Optional[torch.nn.Module]):
        super().__init__()
        self.conv1, self.bn1, self.conv2, self.bn2 = conv1, bn1, conv2, bn2
        self.shortcut = shortcut if shortcut is not None else torch.nn.Identity()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = torch.relu(self.bn1(self.conv1(x)))
        y = self.bn2(self.conv2(y))
        return torch.relu(y + self.shortcut(x))


def equivariant_conv(in_type: enn.FieldType, out_type: enn.FieldType, kernel_size: int, **kwargs) -> enn.R2Conv:
    """A bias-free R2Conv with escnn's generalised He initialisation, its per-weight variances cached per basis:
    computing them was a third of building a model, which every checkpoint load does again. The weights are
    drawn exactly as R2Conv's own initialisation draws them (docs/architecture.md, "escnn")."""
    conv = enn.R2Conv(in_type, out_type, kernel_size, bias=False, initialize=False, **kwargs)
    enn.init.generalized_he_init(conv.weights.data, conv.basisexpansion, cache=True)
    return conv


class EquivariantBasicBlock(enn.EquivariantModule):
    """ResNet basic block (two k x k convolutions, k odd, and a residual) on regular fields."""

    def __init__(self, in_type: enn.FieldType, out_type: enn.FieldType, stride: int = 1, kernel_size: int = 3,
                 **conv_kwargs):
        super().__init__()
        self.in_type, self.out_type = in_type, out_type
        pad = kernel_size // 2
        self.conv1 = equivariant_conv(in_type, out_type, kernel_size, stride=stride, padding=pad, **conv_kwargs)
        self.bn1 = enn.InnerBatchNorm(out_type)
        self.relu1 = enn.ReLU(out_type, inplace=True)
        self.conv2 = equivariant_conv(out_type, out_type, kernel_size, padding=pad, **conv_kwargs)
        self.bn2 = enn.InnerBatchNorm(out_type)
        self.relu2 = enn.ReLU(out_type, inplace=True)
        self.shortcut: Optional[enn.SequentialModule] = None
        if stride != 1 or in_type != out_type:
            self.shortcut = enn.SequentialModule(
                equivariant_conv(in_type, out_type, 1, stride=stride, **conv_kwargs),
                enn.InnerBatchNorm(out_type),
            )

    def forward(self, x: enn.GeometricTensor) -> enn.GeometricTensor:
        y = self.bn2(self.conv2(self.relu1(self.bn1(self.conv1(x)))))
        residual = x if self.shortcut is None else self.shortcut(x)
        return self.relu2(y + residual)

    def evaluate_output_shape(self, input_shape):
        return self.conv1.evaluate_output_shape(input_shape)

    def export(self) -> DenseBasicBlock:
        """Dense copy of the block; call in eval mode (escnn exports the expanded filters)."""
        return DenseBasicBlock(
            self.conv1.export(), self.bn1.export(), self.conv2.export(), self.bn2.export(),
            None if self.shortcut is None else self.shortcut.export(),
        )


def build_backbone(group_order: int = 8, width: float = 1.0, kernels: str = "resnet") -> enn.SequentialModule:
    """ResNet18 on C_N regular fields: 7x7/2 stem, 3x3/2 max-pool, four stages of two basic blocks.

    The input is 3 trivial fields (RGB); the output has 512*width dense channels.
    ``kernels`` picks the block convolutions (see KERNELS).
    """
    if group_order < 1:
        raise ValueError(f"group order N must be >= 1, got {group_order}")
    if width <= 0:
        raise ValueError(f"width multiplier must be > 0, got {width}")
    keep_basis_hashes()
    kernel_size, conv_kwargs = conv_options(kernels, group_order)
    gspace = gspaces.rot2dOnR2(N=group_order)
    in_type = enn.FieldType(gspace, 3 * [gspace.trivial_repr])
    stem_type = regular_fields(gspace, scaled_channels(STEM_CHANNELS, width))
    layers: List[enn.EquivariantModule] = [
        equivariant_conv(in_type, stem_type, 7, stride=2, padding=3, **conv_kwargs),
        enn.InnerBatchNorm(stem_type),
        enn.ReLU(stem_type, inplace=True),
        enn.PointwiseMaxPool(stem_type, kernel_size=3, stride=2, padding=1),
    ]
    current = stem_type
    for stage, (channels, blocks) in enumerate(zip(RESNET18_CHANNELS, RESNET18_BLOCKS)):
        stage_type = regular_fields(gspace, scaled_channels(channels, width))
        for block in range(blocks):
            stride = 2 if stage > 0 and block == 0 else 1
            layers.append(EquivariantBasicBlock(current, stage_type, stride, kernel_size, **conv_kwargs))
            current = stage_type
    return enn.SequentialModule(*layers)
