"""The classical baseline: torchvision's ResNet18 (plain Conv2d, full kernels) as a feature extractor.

At width 1 the module is torchvision's ``resnet18`` itself, so a user's ImageNet
weights file loads into it; other widths scale every stage with torchvision's
own ``BasicBlock``. The attribute names match torchvision's, so the state-dict
keys are torchvision's too.
"""
from __future__ import annotations

import sys
from pathlib import Path
from typing import Dict

import torch

from .backbone import RESNET18_BLOCKS, RESNET18_CHANNELS, STEM_CHANNELS, scaled_channels

# Operators torchvision's import registers fake kernels for without checking its compiled extension.
_OPERATOR_SCHEMAS = {
    "nms": "nms(Tensor dets, Tensor scores, float iou_threshold) -> Tensor",
    "qnms": "qnms(Tensor dets, Tensor scores, float iou_threshold) -> Tensor",
}
_FALLBACK_LIBRARY = []


def import_torchvision_models():
    """``torchvision.models``, importable even where torchvision's compiled operators cannot load.

    PyPI's torchvision 0.28 is a CUDA build: beside a CPU torch its extension
    fails and the import then stops at an unguarded fake-kernel registration of
    ``torchvision::nms``. Declaring the missing schemas lets the pure-Python
    model zoo import; the detection operators stay unavailable, and no model
    built here uses them.
    """
    try:
        import torchvision.models as models
        return models
    except RuntimeError as error:
        if "torchvision::" not in str(error):
            raise
    for name in [m for m in sys.modules if m == "torchvision" or m.startswith("torchvision.")]:
        del sys.modules[name]
    library = torch.library.Library("torchvision", "FRAGMENT")
    for schema in _OPERATOR_SCHEMAS.values():
        library.define(schema)
    _FALLBACK_LIBRARY.append(library)  # the definitions live as long as the library object
    import torchvision.models as models
    return models


class ClassicalResNet18(torch.nn.Module):
    """torchvision's ResNet18 up to its last stage: images [B,3,H,W] -> feature map [B, 512*width, h, w]."""

    def __init__(self, width: float = 1.0):
        super().__init__()
        resnet = import_torchvision_models().resnet
        if width == 1.0:
            net = resnet.resnet18(weights=None)
            self.conv1, self.bn1, self.relu, self.maxpool = net.conv1, net.bn1, net.relu, net.maxpool
            self.layer1, self.layer2, self.layer3, self.layer4 = net.layer1, net.layer2, net.layer3, net.layer4
        else:
            stem = scaled_channels(STEM_CHANNELS, width)
            self.conv1 = torch.nn.Conv2d(3, stem, kernel_size=7, stride=2, padding=3, bias=False)
            self.bn1 = torch.nn.BatchNorm2d(stem)
            self.relu = torch.nn.ReLU(inplace=True)
            self.maxpool = torch.nn.MaxPool2d(kernel_size=3, stride=2, padding=1)
            current = stem
            for stage, (channels, blocks) in enumerate(zip(RESNET18_CHANNELS, RESNET18_BLOCKS)):
                planes = scaled_channels(channels, width)
                stride = 1 if stage == 0 else 2
                layers = []
                for block in range(blocks):
                    downsample = None
                    if block == 0 and (stride != 1 or current != planes):
                        downsample = torch.nn.Sequential(resnet.conv1x1(current, planes, stride),
                                                         torch.nn.BatchNorm2d(planes))
                    layers.append(resnet.BasicBlock(current, planes, stride if block == 0 else 1, downsample))
                    current = planes
                setattr(self, f"layer{stage + 1}", torch.nn.Sequential(*layers))
        self.out_channels = self.layer4[-1].bn2.num_features

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        return self.layer4(self.layer3(self.layer2(self.layer1(x))))

    def load_pretrained(self, path: Path) -> None:
        """Load an ImageNet ResNet18 state dict (torchvision's keys; its ``fc`` classifier is ignored).

        The file is read with ``weights_only=True``; every backbone tensor must be present with the
        right shape, so a file for another network fails with the keys it lacks. BatchNorm's
        ``num_batches_tracked`` counters may be missing (torchvision's published files lack them).
        """
        state: Dict[str, torch.Tensor] = torch.load(Path(path), map_location="cpu", weights_only=True)
        if isinstance(state, dict) and isinstance(state.get("state_dict"), dict):
            state = state["state_dict"]
        if not isinstance(state, dict):
            raise ValueError(f"{path}: expected a ResNet18 state dict, found {type(state).__name__}")
        state = {k: v for k, v in state.items() if not k.startswith("fc.")}
        own = self.state_dict()
        missing = sorted(k for k in set(own) - set(state) if not k.endswith("num_batches_tracked"))
        unexpected = sorted(set(state) - set(own))
        wrong = sorted(k for k in set(own) & set(state) if tuple(own[k].shape) != tuple(state[k].shape))
        if missing or unexpected or wrong:
            problems = [f"{label}: {', '.join(keys[:4])}{' ...' if len(keys) > 4 else ''}"
                        for label, keys in (("missing", missing), ("unexpected", unexpected),
                                            ("shape differs", wrong)) if keys]
            raise ValueError(f"{path} is not a ResNet18 state dict for width {self.out_channels / 512:g} "
                             f"({'; '.join(problems)})")
        self.load_state_dict(state, strict=False)  # only the counters checked above may be absent
