"""The camera-like worlds and their conditions (docs/worlds.md, "Worlds").

Worlds: ``room`` (7-Scenes-sized, 3.2 x 3.0 x 2.5 m, furniture), ``apartment`` (three rooms joined by
doors), ``corridor`` (24 m of repeated doors and windows: places that look alike) and ``hall`` (36 m,
Cambridge-like distances). Each has a mapping route, a test route the mapping never took, and a validation
route: a second walk through the mapped places, unlike both, for ``--val-data`` (docs/worlds.md).

Conditions change what they name and nothing else: ``same`` (the mapping day's light), ``evening`` (other
light positions, warm and dimmer), ``lights_off`` (one source only), ``moved`` (furniture displaced),
``people`` (figures walking through the view) keep the test route's poses; ``handheld`` keeps its path
and rolls the camera through all of +/-180 deg.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from functools import lru_cache
from typing import Callable, Dict, List, Sequence, Tuple

import numpy as np

from . import textures
from .routes import Route
from .scene import Box, Light, Stage, Surface, Walker

CONDITIONS = ("same", "evening", "lights_off", "moved", "people", "handheld")
WARM = (1.0, 0.72, 0.48)
SLAB = 0.1


@dataclass(frozen=True)
class World:
    """A world: its static boxes and furniture, its lights for each lighting, walkers and its routes."""

    name: str
    boxes: Tuple[Box, ...]
    day_lights: Tuple[Light, ...]
    evening_lights: Tuple[Light, ...]
    single_light: Tuple[Light, ...]
    walkers: Tuple[Walker, ...]
    mapping: Tuple[Route, ...]
    test: Tuple[Route, ...]
    bounds: Tuple[Tuple[float, float, float], Tuple[float, float, float]]
    seed: int = 0
    validation: Tuple[Route, ...] = ()

    def stage(self, condition: str) -> Stage:
        """The world as the named condition shows it."""
        if condition not in CONDITIONS:
            raise ValueError(f"unknown condition '{condition}' (choose from {', '.join(CONDITIONS)})")
        boxes = self.boxes
        if condition == "moved":
            boxes = _moved(boxes, np.random.default_rng([self.seed, 77]), self.bounds)
        lights = {"evening": self.evening_lights, "lights_off": self.single_light}.get(condition, self.day_lights)
        walkers = self.walkers if condition == "people" else ()
        return Stage(boxes, lights, walkers, free_roll=condition == "handheld")


def _overlaps(a: Box, b: Box) -> bool:
    return bool(np.all(np.asarray(a.lo) < np.asarray(b.hi)) and np.all(np.asarray(b.lo) < np.asarray(a.hi)))


def _moved(boxes: Tuple[Box, ...], rng: np.random.Generator, bounds) -> Tuple[Box, ...]:
    """Each piece of furniture (boxes sharing a name move together: a monitor stays on its desk) pushed
    0.25-0.5 m along the floor, in the first of a few drawn directions that keeps it inside the world and
    out of every wall; furniture that finds none stays."""
    walls = [b for b in boxes if b.name == "wall"]
    low, high = np.asarray(bounds[0]), np.asarray(bounds[1])
    offsets: Dict[str, np.ndarray] = {}
    for name in dict.fromkeys(b.name for b in boxes if b.movable):
        group = [b for b in boxes if b.movable and b.name == name]
        offsets[name] = np.zeros(3)
        for _ in range(12):
            angle, length = rng.uniform(0, 2 * np.pi), rng.uniform(0.25, 0.5)
            step = length * np.array([np.cos(angle), np.sin(angle), 0.0])
            moved = [b.shifted(step) for b in group]
            inside = all(np.all(np.asarray(b.lo) >= low) and np.all(np.asarray(b.hi) <= high) for b in moved)
            if inside and not any(_overlaps(b, w) for b in moved for w in walls):
                offsets[name] = step
                break
    return tuple(b.shifted(offsets[b.name]) if b.movable else b for b in boxes)


class Materials:
    """The seed's surfaces: each call draws a new crop or procedural texture."""

    def __init__(self, rng: np.random.Generator):
        self.rng = rng

    def photo(self, name: str, size=(256, 256), tile_m=None, roughness=0.7, quarter_turns: int = 0) -> Surface:
        image = np.ascontiguousarray(np.rot90(textures.photo_crop(self.rng, name, size), quarter_turns))
        return Surface(image, tile_m, roughness)

    def brick_wall(self, tile_m: float) -> Surface:
        """scikit-image's brick is a pavement of upright bricks: turned, it is a wall of courses."""
        return self.photo("brick", (512, 512), tile_m, quarter_turns=1)

    def plaster(self, colour=None) -> Surface:
        return Surface(textures.plaster(self.rng, colour=colour), 1.5, 0.9)

    def concrete(self) -> Surface:
        return Surface(textures.concrete(self.rng), 1.2, 0.85)

    def wood(self, tile_m=1.0) -> Surface:
        return Surface(textures.wood(self.rng), tile_m, 0.45)

    def window(self) -> Surface:
        sky = textures.plaster(self.rng, colour=(190, 215, 240))
        return Surface(sky, None, 0.2, emissive=0.9)


def shell(lo, hi, walls: Sequence[Surface], floor: Surface, ceiling: Surface) -> List[Box]:
    """Floor, ceiling and four wall slabs around the inside of [lo, hi] (walls -x, +x, -y, +y)."""
    (x0, y0, z0), (x1, y1, z1) = lo, hi
    t = SLAB
    return [Box((x0 - t, y0 - t, z0 - t), (x1 + t, y1 + t, z0), (floor,), name="floor"),
            Box((x0 - t, y0 - t, z1), (x1 + t, y1 + t, z1 + t), (ceiling,), name="ceiling"),
            Box((x0 - t, y0, z0), (x0, y1, z1), (walls[0],), name="wall"),
            Box((x1, y0, z0), (x1 + t, y1, z1), (walls[1],), name="wall"),
            Box((x0, y0 - t, z0), (x1, y0, z1), (walls[2],), name="wall"),
            Box((x0, y1, z0), (x1, y1 + t, z1), (walls[3],), name="wall")]


def wall_x(x: float, y0: float, y1: float, height: float, surface: Surface,
           doors: Sequence[Tuple[float, float]] = ()) -> List[Box]:
    """A wall across x = const from y0 to y1, with door openings (centre y, width) 2.1 m high."""
    boxes, start = [], y0
    for centre, width in sorted(doors):
        a, b = centre - width / 2, centre + width / 2
        if a > start:
            boxes.append(Box((x - SLAB / 2, start, 0.0), (x + SLAB / 2, a, height), (surface,), name="wall"))
        boxes.append(Box((x - SLAB / 2, a, 2.1), (x + SLAB / 2, b, height), (surface,), name="wall"))
        start = b
    if start < y1:
        boxes.append(Box((x - SLAB / 2, start, 0.0), (x + SLAB / 2, y1, height), (surface,), name="wall"))
    return boxes


def poster(surface: Surface, wall: str, at: float, coordinate: float, z: float, width: float,
           height: float) -> Box:
    """A flat picture 2 cm proud of a wall: ``wall`` names the wall's axis and side ('-x', '+x', '-y', '+y'),
    ``coordinate`` the wall's position, ``at`` the picture's centre along the wall, ``z`` its centre height."""
    depth = 0.02
    sign = 1.0 if wall[0] == "-" else -1.0  # a '-x' wall faces +x
    inner = coordinate + sign * depth
    a, b = (coordinate, inner) if sign > 0 else (inner, coordinate)
    if wall[1] == "x":
        return Box((a, at - width / 2, z - height / 2), (b, at + width / 2, z + height / 2), (surface,), name="poster")
    return Box((at - width / 2, a, z - height / 2), (at + width / 2, b, z + height / 2), (surface,), name="poster")


def furniture(lo, hi, surfaces, name: str) -> Box:
    return Box(tuple(lo), tuple(hi), tuple(surfaces), movable=True, name=name)


def spot(position, target=None, colour=(1.0, 1.0, 1.0), intensity=14.0, cone_deg=60.0) -> Light:
    target = target if target is not None else (position[0], position[1], 0.0)
    return Light("spot", tuple(position), colour, intensity, tuple(target), cone_deg)


def point(position, colour=(1.0, 1.0, 1.0), intensity=6.0) -> Light:
    return Light("point", tuple(position), colour, intensity)


def ellipse(centre, radii, n: int = 10, start: float = 0.0, clockwise: bool = False) -> Tuple[Tuple[float, float], ...]:
    sign = -1.0 if clockwise else 1.0
    angles = start + sign * np.linspace(0, 2 * np.pi, n, endpoint=False)
    return tuple((centre[0] + radii[0] * np.cos(a), centre[1] + radii[1] * np.sin(a)) for a in angles)


def build_room(seed: int) -> World:
    rng = np.random.default_rng([seed, 1])
    m = Materials(rng)
    size = (3.2, 3.0, 2.5)
    boxes = shell((0, 0, 0), size, [m.plaster(), m.brick_wall(1.2), m.plaster(), m.concrete()],
                  m.wood(1.2), m.plaster((235, 235, 232)))
    boxes += [poster(m.photo("astronaut", (256, 320)), "-x", 1.4, 0.0, 1.5, 0.8, 1.0),
              poster(m.photo("chelsea", (320, 240)), "+y", 0.8, 3.0, 1.6, 0.6, 0.45),
              poster(m.photo("rocket", (240, 320)), "-y", 2.3, 0.0, 1.5, 0.6, 0.8),
              poster(m.photo("coffee", (320, 240)), "+x", 2.2, 3.2, 1.6, 0.7, 0.5),
              poster(m.window(), "-y", 0.9, 0.0, 1.6, 0.9, 1.0)]
    desk_top = m.wood(0.8)
    shelf_wood = m.wood(0.9)
    shelf = (m.photo("text", (256, 512)), shelf_wood, shelf_wood, shelf_wood, shelf_wood, shelf_wood)  # books face -x
    boxes += [furniture((0.9, 2.45, 0.0), (2.1, 2.98, 0.75), (desk_top,), "desk"),
              furniture((1.2, 2.6, 0.75), (1.75, 2.95, 1.15), (m.photo("stereo_motorcycle", (256, 192)),), "desk"),
              furniture((2.78, 0.3, 0.0), (3.18, 1.2, 1.8), shelf, "shelf"),
              furniture((0.05, 0.2, 0.0), (0.55, 0.8, 0.95), (m.photo("coins", (256, 256)),), "cabinet"),
              furniture((2.25, 2.2, 0.0), (2.95, 2.9, 0.8), (m.photo("gravel", (256, 256), 0.6),), "armchair"),
              furniture((0.2, 2.2, 0.0), (0.6, 2.6, 0.5), (m.photo("grass", (256, 256), 0.5),), "plant box")]
    day = (spot((1.0, 1.0, 2.45), (1.4, 1.6, 0.0), intensity=9.0), point((2.2, 2.0, 2.1), intensity=4.0),
           point((1.6, 1.5, 2.1), intensity=1.5))
    evening = (point((0.8, 2.3, 1.4), WARM, 2.0), spot((2.7, 0.5, 2.45), (1.8, 1.6, 0.0), WARM, 6.0))
    single = (spot((0.3, 0.3, 2.4), (1.8, 1.8, 0.5), (1.0, 0.95, 0.9), 10.0, 75.0),)
    walkers = (Walker((0.6, 0.6), (2.6, 2.3), m.photo("chelsea", (128, 256)), phase=0.1),
               Walker((2.6, 0.6), (0.7, 2.2), m.photo("astronaut", (128, 256)), speed=0.9, phase=0.6))
    centre = (1.6, 1.45)
    mapping = (Route(ellipse(centre, (0.75, 0.6)), height=1.3, speed=0.3),
               Route(ellipse(centre, (0.5, 0.45), start=1.0, clockwise=True), height=1.65, speed=0.3, phase=2.0),
               Route(ellipse(centre, (0.9, 0.75), start=2.0), height=1.5, speed=0.3, gaze_deg=70, phase=4.0))
    test = (Route(ellipse((1.5, 1.55), (0.62, 0.55), start=0.5, clockwise=True), height=1.45, speed=0.3,
                  gaze_deg=60, gaze_period_s=7.0, phase=1.0),)
    validation = (Route(ellipse((1.7, 1.4), (0.7, 0.5), start=2.5), height=1.4, speed=0.3, gaze_deg=55,
                        gaze_period_s=8.0, phase=3.0),)
    return World("room", tuple(boxes), day, evening, single, walkers, mapping, test, ((0, 0, 0), size), seed,
                 validation)


def build_apartment(seed: int) -> World:
    rng = np.random.default_rng([seed, 2])
    m = Materials(rng)
    size = (12.0, 4.0, 2.6)
    boxes = shell((0, 0, 0), size, [m.plaster(), m.plaster(), m.plaster(), m.plaster()], m.wood(1.2),
                  m.plaster((236, 236, 233)))
    boxes += wall_x(5.0, 0.0, 4.0, 2.6, m.plaster((225, 215, 190)), [(2.0, 0.9)])
    boxes += wall_x(8.0, 0.0, 4.0, 2.6, m.plaster((200, 215, 225)), [(2.0, 0.9)])
    boxes += [poster(m.photo("astronaut", (256, 320)), "-x", 2.0, 0.0, 1.5, 0.9, 1.1),
              poster(m.photo("hubble_deep_field", (320, 240)), "+y", 2.5, 4.0, 1.6, 1.2, 0.9),
              poster(m.window(), "-y", 1.5, 0.0, 1.5, 1.2, 1.2),
              poster(m.photo("coffee", (320, 240)), "+y", 6.5, 4.0, 1.5, 0.8, 0.6),
              poster(m.brick_wall(0.8), "-y", 6.5, 0.0, 1.4, 2.6, 1.0),
              poster(m.window(), "-y", 10.0, 0.0, 1.5, 1.0, 1.2),
              poster(m.photo("moon", (256, 256)), "+x", 2.0, 12.0, 1.5, 0.9, 0.9),
              poster(m.photo("retina", (256, 256)), "+y", 10.5, 4.0, 1.6, 0.6, 0.6)]
    boxes += [furniture((0.3, 2.9, 0.0), (2.5, 3.8, 0.85), (m.photo("gravel", (256, 256), 0.6),), "sofa"),
              furniture((1.8, 0.4, 0.0), (2.8, 1.0, 0.45), (m.wood(0.8),), "coffee table"),
              furniture((3.8, 3.2, 0.0), (4.8, 3.9, 1.9), (m.photo("text", (256, 512)),), "bookcase"),
              furniture((5.2, 0.1, 0.0), (7.8, 0.7, 0.9), (m.concrete(),), "counter"),
              furniture((6.0, 2.6, 0.0), (7.0, 3.4, 0.75), (m.wood(0.8),), "table"),
              furniture((8.4, 2.2, 0.0), (10.4, 3.9, 0.55), (m.photo("immunohistochemistry", (256, 256)),), "bed"),
              furniture((11.2, 0.2, 0.0), (11.9, 1.4, 2.0), (m.wood(0.9),), "wardrobe")]
    day = (spot((2.5, 2.0, 2.55), intensity=12.0), point((6.5, 2.0, 2.2), intensity=5.0),
           point((10.0, 2.0, 2.2), intensity=5.0), point((4.0, 1.0, 2.2), intensity=2.0))
    evening = (point((1.0, 1.0, 1.4), WARM, 2.5), point((7.2, 3.1, 1.3), WARM, 2.0),
               spot((11.0, 3.3, 2.55), (10.0, 2.0, 0.0), WARM, 6.0))
    single = (spot((6.5, 3.6, 2.5), (6.5, 1.0, 0.5), (1.0, 0.95, 0.9), 14.0, 80.0),)
    walkers = (Walker((1.0, 1.8), (4.5, 2.2), m.photo("chelsea", (128, 256)), phase=0.2),
               Walker((5.5, 1.6), (10.5, 1.6), m.photo("astronaut", (128, 256)), phase=0.5))
    through = ((1.2, 1.5), (2.5, 1.0), (3.8, 1.6), (4.6, 2.0), (5.4, 2.0), (6.5, 1.4), (7.4, 2.0),
               (8.6, 2.0), (9.6, 1.3), (11.0, 2.0), (10.2, 2.8), (8.6, 2.0), (7.4, 2.0), (6.4, 2.2),
               (5.4, 2.0), (4.6, 2.0), (3.5, 2.3), (2.2, 2.1), (1.0, 2.2))
    mapping = (Route(through, height=1.35, speed=0.4, closed=False),
               Route(tuple(reversed(through)), height=1.65, speed=0.4, closed=False, phase=2.5))
    test = (Route(((1.5, 1.2), (3.0, 1.8), (4.6, 2.0), (5.4, 2.0), (6.8, 1.9), (7.4, 2.0), (8.6, 2.0),
                   (10.2, 1.6), (10.8, 2.4)), height=1.5, speed=0.4, closed=False, gaze_deg=55, phase=1.2),)
    validation = (Route(((1.2, 2.0), (2.6, 1.5), (4.0, 1.9), (4.6, 2.0), (5.4, 2.0), (6.2, 1.8), (7.4, 2.0),
                         (8.6, 2.0), (9.8, 1.5), (11.0, 1.9)), height=1.55, speed=0.4, closed=False, gaze_deg=50,
                        gaze_period_s=8.0, phase=2.0),)
    return World("apartment", tuple(boxes), day, evening, single, walkers, mapping, test, ((0, 0, 0), size), seed,
                 validation)


def build_corridor(seed: int) -> World:
    rng = np.random.default_rng([seed, 3])
    m = Materials(rng)
    size = (24.0, 2.0, 2.6)
    boxes = shell((0, 0, 0), size, [m.plaster(), m.plaster(), m.plaster(), m.plaster()], m.concrete(),
                  m.plaster((236, 236, 233)))
    door = Surface(textures.door_panel(rng), None, 0.5)
    window = m.window()
    for k in range(8):
        x = 1.5 + 3.0 * k
        boxes += [poster(door, "+y", x, 2.0, 1.05, 0.9, 2.1), poster(window, "-y", x, 0.0, 1.6, 1.0, 0.9)]
        if k < 7:  # the -y doors sit between the windows
            boxes.append(poster(door, "-y", x + 1.5, 0.0, 1.05, 0.9, 2.1))
    boxes += [poster(m.photo("astronaut", (256, 320)), "+y", 7.5, 2.0, 1.5, 0.6, 0.8),
              poster(m.photo("rocket", (240, 320)), "+y", 16.5, 2.0, 1.5, 0.6, 0.8),
              poster(m.photo("page", (320, 240)), "-x", 1.0, 0.0, 1.5, 1.0, 0.75),
              furniture((23.3, 0.4, 0.0), (23.9, 1.6, 1.0), (m.wood(0.8),), "bench")]
    day = (spot((12.0, 1.0, 2.55), intensity=10.0, cone_deg=75.0),
           *(point((2.0 + 4.0 * k, 1.0, 2.25), intensity=4.0) for k in range(6)))
    evening = tuple(point((4.0 + 4.0 * k, 1.6, 2.0), WARM, 1.8) for k in range(5))
    single = (spot((12.0, 1.0, 2.55), (12.0, 1.0, 0.0), (1.0, 0.95, 0.9), 14.0, 85.0),)
    walkers = (Walker((3.0, 0.6), (20.0, 0.6), m.photo("chelsea", (128, 256)), phase=0.3),
               Walker((18.0, 1.4), (4.0, 1.4), m.photo("astronaut", (128, 256)), phase=0.1))
    mapping = (Route(((1.0, 1.0), (8.0, 1.1), (16.0, 0.9), (23.0, 1.0)), height=1.4, speed=0.5, gaze_deg=65,
                     closed=False),
               Route(((23.0, 1.15), (16.0, 1.1), (8.0, 0.9), (1.0, 1.0)), height=1.6, speed=0.5, gaze_deg=65,
                     closed=False, phase=3.0))
    test = (Route(((2.0, 0.8), (12.0, 1.2), (22.0, 0.8)), height=1.5, speed=0.5, gaze_deg=60, gaze_period_s=7.0,
                  closed=False, phase=1.7),)
    validation = (Route(((1.5, 1.25), (9.0, 0.8), (17.0, 1.25), (22.5, 0.85)), height=1.45, speed=0.5, gaze_deg=55,
                        gaze_period_s=8.0, closed=False, phase=0.6),)
    return World("corridor", tuple(boxes), day, evening, single, walkers, mapping, test, ((0, 0, 0), size), seed,
                 validation)


def build_hall(seed: int) -> World:
    rng = np.random.default_rng([seed, 4])
    m = Materials(rng)
    size = (36.0, 14.0, 6.0)
    boxes = shell((0, 0, 0), size, [m.brick_wall(1.5), m.brick_wall(1.5),
                                    m.concrete(), m.plaster()], m.concrete(), m.plaster((230, 230, 228)))
    for x in (6.0, 12.0, 18.0, 24.0, 30.0):
        for y in (4.5, 9.5):
            boxes.append(Box((x - 0.3, y - 0.3, 0.0), (x + 0.3, y + 0.3, 6.0), (m.concrete(),), name="column"))
    names = ("astronaut", "chelsea", "rocket", "coffee", "hubble_deep_field", "stereo_motorcycle", "moon", "coins")
    for k, name in enumerate(names):
        boxes.append(poster(m.photo(name, (320, 240)), "+y" if k % 2 else "-y", 3.0 + 4.2 * k, 14.0 if k % 2 else 0.0,
                            2.2, 2.4, 1.8))
    boxes += [poster(m.window(), "+y", 8.0 + 8.0 * k, 14.0, 4.5, 3.0, 1.6) for k in range(3)]
    boxes += [furniture((8.0, 6.5, 0.0), (10.0, 7.5, 1.0), (m.wood(0.8),), "kiosk"),
              furniture((21.0, 6.3, 0.0), (22.5, 7.7, 1.2), (m.photo("gravel", (256, 256), 0.6),), "planter"),
              furniture((33.0, 10.5, 0.0), (35.5, 13.5, 1.1), (m.wood(0.8),), "counter")]
    day = (spot((18.0, 7.0, 5.9), intensity=150.0, cone_deg=80.0),
           *(point((3.0 + 6.0 * i, 3.5 + 7.0 * j, 5.3), intensity=25.0) for i in range(6) for j in range(2)))
    evening = tuple(point((6.0 + 8.0 * i, 7.0, 4.0), WARM, 12.0) for i in range(4))
    single = (spot((18.0, 7.0, 5.9), (18.0, 7.0, 0.0), (1.0, 0.95, 0.9), 120.0, 85.0),)
    walkers = (Walker((4.0, 7.0), (32.0, 7.0), m.photo("chelsea", (128, 256)), speed=1.3, phase=0.2),
               Walker((28.0, 2.5), (6.0, 11.5), m.photo("astronaut", (128, 256)), phase=0.7))
    loop = ((2.5, 2.5), (18.0, 2.2), (33.5, 2.5), (33.5, 7.0), (18.0, 7.0), (2.5, 7.0), (2.5, 11.5),
            (18.0, 11.8), (33.5, 11.5))
    mapping = (Route(loop, height=1.5, speed=1.0, gaze_deg=55, gaze_period_s=12.0, closed=False),)
    test = (Route(((3.5, 3.3), (18.0, 3.0), (32.0, 3.5), (32.5, 10.5), (18.0, 10.8), (4.0, 10.5)), height=1.6,
                  speed=1.0, gaze_deg=50, gaze_period_s=10.0, closed=False, phase=2.2),)
    validation = (Route(((3.0, 2.9), (18.0, 3.2), (33.0, 2.9), (32.8, 8.0), (18.0, 7.6), (3.5, 8.0)), height=1.4,
                        speed=1.0, gaze_deg=60, gaze_period_s=9.0, closed=False, phase=0.5),)
    return World("hall", tuple(boxes), day, evening, single, walkers, mapping, test, ((0, 0, 0), size), seed,
                 validation)


BUILDERS: Dict[str, Callable[[int], World]] = {
    "room": build_room, "apartment": build_apartment, "corridor": build_corridor, "hall": build_hall}
WORLDS = tuple(BUILDERS)


@lru_cache(maxsize=4)
def world_of(name: str, seed: int = 0) -> World:
    """The world ``name`` of ``seed``, built once per process."""
    if name not in BUILDERS:
        raise ValueError(f"unknown world '{name}' (choose from {', '.join(WORLDS)})")
    return BUILDERS[name](seed)


def with_routes(world: World, mapping: Tuple[Route, ...], test: Tuple[Route, ...]) -> World:
    """The same world walked along other routes (tests use short ones)."""
    return replace(world, mapping=mapping, test=test)
