"""E-PoseNet: equivariant ResNet18 features, spatial pooling and a pose head (the paper's MLP or a
roll-equivariant one, see :mod:`eposenet_core.models.heads`).

``EPoseNet`` is the trainable escnn model; ``EPoseNet.export()`` returns an
``ExportedEPoseNet`` made of plain torch layers only, which TorchScript can
save and which runs without escnn installed.
"""
from __future__ import annotations

import copy
from dataclasses import asdict, dataclass
from typing import Dict, Sequence, Tuple

import torch
from escnn import nn as enn

from .backbone import build_backbone
from .classical_backbone import ClassicalResNet18
from .heads import HeadOutput, PoseOutput, build_head

# 'escnn': the C_N-equivariant ResNet18 (N=1 is escnn's band-limited classical basis);
# 'resnet18': torchvision's ResNet18, plain Conv2d with full kernels (group order 1).
BACKBONES = ("escnn", "resnet18")

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


@dataclass(frozen=True)
class ModelConfig:
    """Architecture hyper-parameters; stored with checkpoints so a model can be rebuilt."""

    group_order: int = 8
    width: float = 1.0
    # Two-layer lifting MLP, PoseNet lineage: 512 backbone features -> 1024 -> 2048.
    mlp_dims: Tuple[int, int] = (1024, 2048)
    # 'mlp' (the paper's, mixes orientation channels) or 'equivariant' (roll-equivariant pose).
    head: str = "mlp"
    backbone: str = "escnn"
    # block convolutions of the escnn backbone: 'resnet' (3x3) or 'e2wrn' (5x5 for N > 4), see models/backbone.py
    kernels: str = "resnet"
    # per-frame log-scales (s_t, s_q) as a third output, for a calibrated per-frame covariance
    uncertainty: bool = False
    image_mean: Tuple[float, float, float] = IMAGENET_MEAN
    image_std: Tuple[float, float, float] = IMAGENET_STD

    def __post_init__(self) -> None:
        """Refuse combinations that cannot be built before any escnn basis is computed (seconds at N=1)."""
        if self.backbone == "resnet18" and self.group_order != 1:
            raise ValueError("the resnet18 backbone has no rotation group: its group order is 1")
        if self.head == "equivariant" and self.group_order < 2:
            raise ValueError("the equivariant head needs group order N >= 2 (N=1 has no rotation to follow)")

    def to_dict(self) -> Dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, values: Dict) -> "ModelConfig":
        known = {f: values[f] for f in cls.__dataclass_fields__ if f in values}
        if known.get("backbone", "escnn") not in BACKBONES:
            raise ValueError(f"unknown backbone '{known['backbone']}' (choose from {', '.join(BACKBONES)})")
        for key in ("mlp_dims", "image_mean", "image_std"):
            if key in known:
                known[key] = tuple(known[key])
        return cls(**known)


class ImageNormalizer(torch.nn.Module):
    """Per-channel normalisation of RGB images in [0, 1]; the statistics travel with the model."""

    def __init__(self, mean: Sequence[float], std: Sequence[float]):
        super().__init__()
        self.register_buffer("mean", torch.tensor(mean, dtype=torch.float32).view(1, 3, 1, 1))
        self.register_buffer("std", torch.tensor(std, dtype=torch.float32).view(1, 3, 1, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) / self.std


class ExportedEPoseNet(torch.nn.Module):
    """Dense, escnn-free E-PoseNet for inference: images [B,3,H,W] in [0,1] -> (positions, quaternions)."""

    def __init__(self, normalizer: ImageNormalizer, backbone: torch.nn.Module, head: PoseOutput):
        super().__init__()
        self.normalizer = normalizer
        self.backbone = backbone
        self.head = head

    def pooled(self, x: torch.Tensor) -> torch.Tensor:
        return self.backbone(self.normalizer(x)).mean(dim=(2, 3))

    def forward(self, x: torch.Tensor) -> HeadOutput:
        return self.head(self.pooled(x))


class DescribedEPoseNet(ExportedEPoseNet):
    """The dense network as exported: (positions, quaternions, descriptors, roll phases), the last two for
    retrieval (see :mod:`eposenet_core.runtime.retrieval`)."""

    def forward(self, x: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        position, quaternion, _, descriptor, phase = self.head.regress(self.pooled(x))
        return position, quaternion, descriptor, phase


class DescribedUncertainEPoseNet(ExportedEPoseNet):
    """As :class:`DescribedEPoseNet`, with the per-frame log-scales after the quaternions."""

    def forward(self, x: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor,
                                                torch.Tensor]:
        position, quaternion, z, descriptor, phase = self.head.regress(self.pooled(x))
        return position, quaternion, self.head.log_scale(z), descriptor, phase


class EPoseNet(torch.nn.Module):
    """The trainable E-PoseNet: C_N-equivariant ResNet18 (or the classical torchvision ResNet18),
    spatial average pooling, a pose head."""

    def __init__(self, config: ModelConfig = ModelConfig()):
        super().__init__()
        self.config = config
        self.normalizer = ImageNormalizer(config.image_mean, config.image_std)
        if config.backbone == "resnet18":
            self.backbone = ClassicalResNet18(config.width)
            fields = self.backbone.out_channels
        else:
            self.backbone = build_backbone(config.group_order, config.width, config.kernels)
            fields = len(self.backbone.out_type)
        # Average over space only: every field keeps its N orientation channels,
        # which carry the camera roll the orientation head needs.
        self.head = build_head(config.head, fields, config.group_order, config.mlp_dims, config.uncertainty)

    @property
    def is_equivariant(self) -> bool:
        """True for the escnn backbone, whose feature map is a GeometricTensor of C_N regular fields."""
        return self.config.backbone != "resnet18"

    def features(self, x: torch.Tensor) -> enn.GeometricTensor:
        """Equivariant backbone feature map of RGB images in [0, 1], as an escnn GeometricTensor."""
        if not self.is_equivariant:
            raise ValueError("the resnet18 backbone has no equivariant feature fields")
        return self.backbone(enn.GeometricTensor(self.normalizer(x), self.backbone.in_type))

    def feature_map(self, x: torch.Tensor) -> torch.Tensor:
        """Backbone feature map [B, C, h, w] of RGB images in [0, 1], whichever the backbone."""
        if self.is_equivariant:
            return self.features(x).tensor
        return self.backbone(self.normalizer(x))

    def forward(self, x: torch.Tensor) -> HeadOutput:
        return self.head(self.feature_map(x).mean(dim=(2, 3)))

    def set_position_statistics(self, mean: Sequence[float], scale: Sequence[float]) -> None:
        """Store the training set's position mean/scale; the head regresses standardised positions."""
        with torch.no_grad():
            self.head.position_mean.copy_(torch.as_tensor(mean, dtype=torch.float32))
            self.head.position_scale.copy_(torch.as_tensor(scale, dtype=torch.float32))

    def export(self, described: bool = True) -> ExportedEPoseNet:
        """Plain-torch copy of the model in eval mode, by default with the retrieval outputs after the pose
        (:class:`DescribedEPoseNet`); this model's own mode is left unchanged."""
        was_training = self.training
        self.eval()
        kind = ExportedEPoseNet
        if described:
            kind = DescribedUncertainEPoseNet if self.config.uncertainty else DescribedEPoseNet
        try:
            backbone = self.backbone.export() if self.is_equivariant else copy.deepcopy(self.backbone)
            dense = kind(copy.deepcopy(self.normalizer), backbone, copy.deepcopy(self.head))
        finally:
            self.train(was_training)
        return dense.eval()


def count_parameters(module: torch.nn.Module, trainable_only: bool = True) -> int:
    """Number of (trainable) parameters of ``module``."""
    return sum(p.numel() for p in module.parameters() if p.requires_grad or not trainable_only)


@dataclass
class ParameterReport:
    """Trainable parameters of the escnn model and dense parameters of its export."""

    group_order: int
    width: float
    backbone_trainable: int
    model_trainable: int
    backbone_exported: int
    model_exported: int


def parameter_report(config: ModelConfig) -> ParameterReport:
    """Count parameters of a freshly built model and of its dense export."""
    model = EPoseNet(config)
    dense = model.export()
    return ParameterReport(
        group_order=config.group_order,
        width=config.width,
        backbone_trainable=count_parameters(model.backbone),
        model_trainable=count_parameters(model),
        backbone_exported=count_parameters(dense.backbone, trainable_only=False),
        model_exported=count_parameters(dense, trainable_only=False),
    )
