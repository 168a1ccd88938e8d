"""escnn's kernel bases keep the hash they first compute.

torch hashes every child module each time it walks a model: ``train()``,
``eval()``, ``state_dict()``, the dense ``export()``. escnn's basis-expansion
modules hash their kernel basis, and a basis's ``__hash__`` walks all of its
content. A C_8 ResNet18 then spends a tenth of a second or more hashing on each
walk, and training walks the model several times an epoch. The bases do not
change once built, so each one computes its hash once and keeps it
(docs/architecture.md, "escnn").
"""
from __future__ import annotations

import functools
from typing import Callable

from escnn.kernels.basis import KernelBasis

_CACHED = "_eposenet_cached_hash"


def _keeping(hash_function: Callable[[object], int]) -> Callable[[object], int]:
    @functools.wraps(hash_function)
    def kept_hash(self) -> int:
        state = self.__dict__
        if _CACHED not in state:
            state[_CACHED] = kept_hash.original(self)
        return state[_CACHED]

    kept_hash.original = hash_function  # type: ignore[attr-defined]
    return kept_hash


def keep_basis_hashes() -> None:
    """Make every kernel basis class defined so far keep its first hash (idempotent)."""
    classes = [KernelBasis]
    while classes:
        cls = classes.pop()
        classes.extend(cls.__subclasses__())
        own = cls.__dict__.get("__hash__")
        if own is not None and not hasattr(own, "original"):
            cls.__hash__ = _keeping(own)
