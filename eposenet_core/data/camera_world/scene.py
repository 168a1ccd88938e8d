"""What a world is made of, independent of the renderer: textured boxes, lights and walking figures."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional, Sequence, Tuple

import numpy as np


@dataclass(frozen=True)
class Surface:
    """A material: an RGB uint8 texture, the metres one copy of it spans (None: stretched once over each
    face) and its PBR roughness; ``emissive`` makes it glow (windows, screens)."""

    texture: np.ndarray
    tile_m: Optional[float] = None
    roughness: float = 0.8
    metallic: float = 0.0
    emissive: float = 0.0


@dataclass(frozen=True)
class Box:
    """An axis-aligned box from ``lo`` to ``hi`` (metres), one surface for all faces or one per face in the
    order -x, +x, -y, +y, -z, +z. ``movable`` marks furniture the ``moved`` condition displaces."""

    lo: Tuple[float, float, float]
    hi: Tuple[float, float, float]
    surfaces: Tuple[Surface, ...]
    movable: bool = False
    name: str = ""

    def surface(self, face: int) -> Surface:
        return self.surfaces[face] if len(self.surfaces) == 6 else self.surfaces[0]

    def shifted(self, offset: Sequence[float]) -> "Box":
        o = np.asarray(offset, float)
        return Box(tuple(np.asarray(self.lo) + o), tuple(np.asarray(self.hi) + o), self.surfaces, self.movable,
                   self.name)


@dataclass(frozen=True)
class Light:
    """A light: ``kind`` 'spot' (casts shadows), 'point' or 'directional'; spots and directional lights
    shine from ``position`` towards ``target``; intensity in pyrender's units (candela for point and spot)."""

    kind: str
    position: Tuple[float, float, float]
    colour: Tuple[float, float, float] = (1.0, 1.0, 1.0)
    intensity: float = 10.0
    target: Tuple[float, float, float] = (0.0, 0.0, 0.0)
    cone_deg: float = 55.0


@dataclass(frozen=True)
class Walker:
    """A person walking to and fro between two floor points at ``speed`` m/s, starting at ``phase`` of the way."""

    start: Tuple[float, float]
    end: Tuple[float, float]
    clothing: Surface
    speed: float = 1.1
    phase: float = 0.0
    height: float = 1.75

    def position(self, t: float) -> np.ndarray:
        a, b = np.asarray(self.start, float), np.asarray(self.end, float)
        length = float(np.linalg.norm(b - a)) + 1e-9
        s = (self.phase * 2 * length + self.speed * t) % (2 * length)
        along = s if s <= length else 2 * length - s
        return a + (b - a) * along / length

    def boxes(self, t: float) -> Tuple[Box, Box]:
        """Body and head at time ``t``."""
        x, y = self.position(t)
        body = Box((x - 0.22, y - 0.15, 0.0), (x + 0.22, y + 0.15, self.height - 0.25), (self.clothing,))
        head = Box((x - 0.1, y - 0.11, self.height - 0.24), (x + 0.1, y + 0.11, self.height), (self.clothing,))
        return body, head


@dataclass(frozen=True)
class Stage:
    """One world under one condition: what the renderer draws, and whether the camera rolls freely."""

    boxes: Tuple[Box, ...]
    lights: Tuple[Light, ...]
    walkers: Tuple[Walker, ...] = field(default_factory=tuple)
    ambient: float = 0.04
    free_roll: bool = False
