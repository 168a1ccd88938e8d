"""E-PoseNet: equivariant ResNet18 features, spatial pooling and a pose head (the paper's MLP or a
roll-equivariant one, see :mod:`eposenet_core.heads`).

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
from .heads import PoseOutput, build_head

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
    image_mean: Tuple[float, float, float] = IMAGENET_MEAN
    image_std: Tuple[float, float, float] = IMAGENET_STD

    def to_dict(self) -> Dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, values: Dict) -> "ModelConfig":
        known = {f: values[f] for f in cls.__dataclass_fields__ if f in values}
        known.setdefault("head", "mlp")  # checkpoints from before the head option had the paper's MLP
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

    def forward(self, x: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor]:
        features = self.backbone(self.normalizer(x))
        return self.head(features.mean(dim=(2, 3)))


class EPoseNet(torch.nn.Module):
    """The trainable E-PoseNet: C_N-equivariant ResNet18, spatial average pooling, a pose head."""

    def __init__(self, config: ModelConfig = ModelConfig()):
        super().__init__()
        self.config = config
        self.normalizer = ImageNormalizer(config.image_mean, config.image_std)
        self.backbone = build_backbone(config.group_order, config.width)
        # Average over space only: every field keeps its N orientation channels,
        # which carry the camera roll the orientation head needs.
        self.head = build_head(config.head, len(self.backbone.out_type), config.group_order, config.mlp_dims)

    def features(self, x: torch.Tensor) -> enn.GeometricTensor:
        """Backbone feature map of RGB images in [0, 1], as an escnn GeometricTensor."""
        return self.backbone(enn.GeometricTensor(self.normalizer(x), self.backbone.in_type))

    def forward(self, x: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor]:
        return self.head(self.features(x).tensor.mean(dim=(2, 3)))

    def set_position_statistics(self, mean: Sequence[float], scale: Sequence[float]) -> None:
        """Store the training set's position mean/scale; the head regresses standardised positions."""
        with torch.no_grad():
            self.head.position_mean.copy_(torch.as_tensor(mean, dtype=torch.float32))
            self.head.position_scale.copy_(torch.as_tensor(scale, dtype=torch.float32))

    def export(self) -> ExportedEPoseNet:
        """Plain-torch copy of the model in eval mode; this model's own mode is left unchanged."""
        was_training = self.training
        self.eval()
        try:
            dense = ExportedEPoseNet(
                copy.deepcopy(self.normalizer), self.backbone.export(), copy.deepcopy(self.head)
            )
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
