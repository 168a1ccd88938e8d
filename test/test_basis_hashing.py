"""escnn's kernel bases keep their first hash (eposenet_core/models/basis_hashing.py): the kept value is
escnn's own, and walking the model again does not recompute it."""
import pytest
from escnn.kernels.basis import KernelBasis
from escnn.nn.modules.basismanager.basisexpansion_singleblock import SingleBlockBasisExpansion

from eposenet_core.models.epose_net import EPoseNet, ModelConfig


def model(group_order: int) -> EPoseNet:
    return EPoseNet(ModelConfig(group_order=group_order, width=0.125, mlp_dims=(8, 8)))


def bases(network):
    """The kernel bases of every convolution (escnn keeps them as plain attributes, not child modules)."""
    return [m.basis for _, m in network.named_modules(remove_duplicate=False)
            if isinstance(m, SingleBlockBasisExpansion)]


def kept_classes():
    found, stack = [], [KernelBasis]
    while stack:
        cls = stack.pop()
        stack.extend(cls.__subclasses__())
        if hasattr(cls.__dict__.get("__hash__"), "original"):
            found.append(cls)
    return found


@pytest.mark.parametrize("group_order", [4, 8])
def test_every_kept_hash_is_escnns_own(group_order, monkeypatch):
    network = model(group_order)
    network.eval()
    network.train()
    found = bases(network)
    assert len(found) >= 20  # at least one per convolution
    kept = [hash(basis) for basis in found]
    with monkeypatch.context() as patch:  # escnn's own hashes, computed from scratch
        for cls in kept_classes():
            patch.setattr(cls, "__hash__", cls.__dict__["__hash__"].original)
        assert [hash(basis) for basis in found] == kept


def test_a_walk_of_the_model_computes_no_hash_again(monkeypatch):
    network = model(8)
    network.eval()
    calls = []
    for cls in kept_classes():
        kept = cls.__dict__["__hash__"]
        monkeypatch.setattr(kept, "original", lambda self, original=kept.original: calls.append(self) or original(self))
    network.train()
    network.eval()
    assert calls == []
    # the check can fail: a basis that has not kept its hash computes it on the next walk
    first = bases(network)[0]
    del first.__dict__["_eposenet_cached_hash"]
    network.train()
    assert first in calls
