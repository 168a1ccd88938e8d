"""The one parser of device names ('cpu', 'cuda', 'cuda:K', 'auto') that the trainer, both runtimes and
the node share, so each refuses a bad name with the same message. No torch: the node uses it."""
from __future__ import annotations

import re
from typing import Optional, Tuple

DEVICE_HELP = "cpu, cuda, cuda:K or auto"
_PATTERN = re.compile(r"(cpu|auto|cuda)(?::(\d+))?")


def parse_device(name: str) -> Tuple[str, Optional[int]]:
    """(kind, CUDA index or None) of a device name; ValueError naming the accepted forms otherwise."""
    match = _PATTERN.fullmatch(str(name).strip())
    if match is None or (match.group(2) is not None and match.group(1) != "cuda"):
        raise ValueError(f"device must be {DEVICE_HELP}, not '{name}'")
    return match.group(1), None if match.group(2) is None else int(match.group(2))
