"""Untrained E-PoseNets with non-trivial BatchNorm statistics, built once per process: escnn takes a second
or more to build each, and the equivariance tests only read them."""
from functools import lru_cache

import torch

from eposenet_core.models.epose_net import EPoseNet, ModelConfig

SIDE = 65  # 1 mod 32: rot90 is exact through every stride


def random_model(group_order: int, head: str = "equivariant") -> EPoseNet:
    """A width-0.25 model in eval mode with position statistics and BatchNorm statistics of random images.
    Shared: callers must not train or modify it."""
    return _built(group_order, head)


@lru_cache(maxsize=None)
def _built(group_order: int, head: str) -> EPoseNet:
    generator = torch.Generator().manual_seed(group_order)
    torch.manual_seed(group_order)
    model = EPoseNet(ModelConfig(group_order=group_order, width=0.25, mlp_dims=(32, 32), head=head))
    model.set_position_statistics([1.0, -2.0, 0.5], [2.0, 1.0, 0.5])
    model.train()
    with torch.no_grad():
        for _ in range(2):
            model(torch.rand(4, 3, SIDE, SIDE, generator=generator))
    return model.eval()
