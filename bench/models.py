"""The models the accuracy benchmarks compare, named so that benchmarks of one protocol share their runs."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import List, Optional, Tuple

from eposenet_core.training.trainer import default_kernels


@dataclass(frozen=True)
class Model:
    """One trainer configuration: backbone, group order, head, kernel choice (None: the trainer's default for
    the group order) and width, and any further trainer options (``extra``, named ``tag`` in the run folder)."""

    group_order: int = 8
    head: str = "equivariant"
    width: float = 0.25
    backbone: str = "escnn"
    kernels: Optional[str] = None
    extra: Tuple[str, ...] = ()
    tag: str = ""

    @property
    def kernel_choice(self) -> str:
        """The block convolutions this model trains with (ResNet18's own for the torchvision backbone)."""
        return self.kernels or default_kernels(self.group_order, self.backbone)

    @property
    def key(self) -> str:
        """Run-folder name: equal configurations share the same runs across benchmarks."""
        parts = ["resnet18" if self.backbone == "resnet18" else f"n{self.group_order}_{self.head}"]
        if self.kernel_choice != "resnet":
            parts.append(self.kernel_choice)
        return "_".join(parts + [f"w{self.width:.4g}"] + ([self.tag] if self.tag else []))

    @property
    def options(self) -> List[str]:
        """Trainer options selecting this model (after the protocol's settings, so they win)."""
        opts = ["--backbone", self.backbone, "--width", f"{self.width:.4g}", "--head", self.head]
        if self.backbone == "escnn":
            opts += ["--group-order", str(self.group_order), "--kernels", self.kernel_choice]
        return opts + list(self.extra)

    @property
    def label(self) -> str:
        extra = f", {' '.join(self.extra)}" if self.extra else ""
        if self.backbone == "resnet18":
            return f"torchvision ResNet18, width {self.width:.3g}{extra}"
        name = "E-PoseNet" if self.group_order > 1 else "escnn classical basis"
        # where the choice changes the kernel size (N > 4), the label names it
        kernels = {"e2wrn": ", e2wrn 5x5 kernels", "resnet": ", 3x3 kernels"}[self.kernel_choice] \
            if self.group_order > 4 else ""
        return f"{name} N={self.group_order}, {self.head} head{kernels}, width {self.width:.3g}{extra}"


def parameter_matched(group_order: int, base_width: float, **kwargs) -> Model:
    """C_N model with about the trainable parameters of N=1 at ``base_width``: width times sqrt(N)
    (a regular field of N channels has about 1/N of the free filter coefficients per channel pair)."""
    head = "equivariant" if group_order > 1 else "mlp"
    return Model(group_order, kwargs.pop("head", head), base_width * math.sqrt(group_order), **kwargs)
