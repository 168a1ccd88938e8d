"""A world's stage drawn by pyrender (OpenGL; headless through EGL on Mesa's llvmpipe), then through the
camera model: the ideal pinhole colour and depth, and the distorted, exposed, noisy frame.

pyrender allows four lights of each kind in a frame; long worlds have more, so each frame lights the
scene with the four of each kind nearest the camera (far lights add little under 1/d^2 falloff). Every
spot light casts a shadow map, and on llvmpipe each costs about 0.1 s of a 640x480 frame
(percentage-closer filtering in every fragment), so the worlds light their ceilings with point lights and
keep one spot (docs/worlds.md).
"""
from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from typing import Dict, List, Optional, Tuple

import numpy as np

from .camera import CameraModel, LensWarp, to_linear
from .scene import Box, Light, Stage, Surface

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")  # before OpenGL is first imported: no display here
# PyOpenGL logs at INFO that its optional C accelerator is missing; the commands log INFO to the user
logging.getLogger("OpenGL").setLevel(logging.WARNING)

# OpenCV camera axes (x right, y down, z forward) to OpenGL's (x right, y up, z backward)
CV_TO_GL = np.diag([1.0, -1.0, -1.0])
LIGHTS_PER_KIND = 4
Z_NEAR, Z_FAR = 0.05, 100.0
# face order of Box.surfaces: -x, +x, -y, +y, -z, +z; each face as (axis, side, in-plane axes u, v)
FACES = ((0, 0, 1, 2), (0, 1, 1, 2), (1, 0, 0, 2), (1, 1, 0, 2), (2, 0, 0, 1), (2, 1, 0, 1))


class RendererUnavailable(RuntimeError):
    """No OpenGL context could be made (no EGL library, or no pyrender): says what to install."""


def _face_mesh(box: Box, face: int) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Vertices, triangles (outward winding), normals and texture coordinates of one face of a box."""
    axis, side, u_axis, v_axis = FACES[face]
    lo, hi = np.asarray(box.lo, float), np.asarray(box.hi, float)
    corners = []
    for du, dv in ((0, 0), (1, 0), (1, 1), (0, 1)):
        p = lo.copy()
        p[axis] = hi[axis] if side else lo[axis]
        p[u_axis] = hi[u_axis] if du else lo[u_axis]
        p[v_axis] = hi[v_axis] if dv else lo[v_axis]
        corners.append(p)
    vertices = np.stack(corners)
    normal = np.zeros(3)
    normal[axis] = 1.0 if side else -1.0
    triangles = np.array([[0, 1, 2], [0, 2, 3]])
    if np.dot(np.cross(vertices[1] - vertices[0], vertices[2] - vertices[0]), normal) < 0:
        triangles = triangles[:, ::-1]
    surface = box.surface(face)
    extent_u, extent_v = hi[u_axis] - lo[u_axis], hi[v_axis] - lo[v_axis]
    if surface.tile_m:
        su, sv = extent_u / surface.tile_m, extent_v / surface.tile_m
    else:
        su = sv = 1.0
    # pyrender uploads row 0 of an image as texture v = 0, so v rises with height and pictures stand upright
    uv = np.array([[0, 0], [su, 0], [su, sv], [0, sv]], float)
    flip_u = (axis == 0 and side == 0) or (axis == 1 and side == 1)  # seen from inside, u runs right
    if flip_u:
        uv[:, 0] = su - uv[:, 0]
    return vertices, triangles, np.repeat(normal[None], 4, axis=0), uv


@dataclass
class RenderedFrame:
    """The camera's linear colour [H,W,3] (before exposure) and depth [H,W] (metres; 0: nothing)."""

    linear: np.ndarray
    depth: np.ndarray


class WorldRenderer:
    """Draws one stage from camera-to-world poses; ``close()`` frees the OpenGL context."""

    def __init__(self, stage: Stage, camera: CameraModel, shadows: bool = True):
        try:
            import pyrender
        except ImportError as exc:
            raise RendererUnavailable(f"the camera-like worlds need pyrender2 and its trimesh ({exc}); "
                                      "pip install 'eposenet_ros[worlds]'") from exc
        self._pyrender = pyrender
        self.stage = stage
        self.camera = camera
        self.warp = LensWarp(camera)
        self.shadows = shadows
        self._materials: Dict[int, object] = {}
        self.scene = pyrender.Scene(ambient_light=np.full(3, stage.ambient), bg_color=np.zeros(4))
        self.scene.add(self._mesh(stage.boxes))
        self._walker_nodes: List[object] = []
        view = self.warp.view
        self._camera_node = self.scene.add(pyrender.IntrinsicsCamera(view.fx, view.fy, view.cx, view.cy,
                                                                     znear=Z_NEAR, zfar=Z_FAR))
        self._light_nodes: Dict[int, object] = {}
        try:
            self._renderer = pyrender.OffscreenRenderer(view.width, view.height)
        except Exception as exc:  # EGL missing or failing: pyrender raises several types
            raise RendererUnavailable(f"cannot open an OpenGL context through EGL ({type(exc).__name__}: {exc}); "
                                      "install Mesa's EGL (Debian: apt-get install libegl1 libegl-mesa0 "
                                      "libgl1-mesa-dri)") from exc

    def _material(self, surface: Surface):
        key = id(surface)
        if key not in self._materials:
            p = self._pyrender
            sampler = p.Sampler(wrapS=p.GLTF.REPEAT, wrapT=p.GLTF.REPEAT)
            texture = p.Texture(source=surface.texture, source_channels="RGB", sampler=sampler)
            emissive = np.full(3, surface.emissive) if surface.emissive else None
            self._materials[key] = p.MetallicRoughnessMaterial(
                baseColorTexture=texture, metallicFactor=surface.metallic, roughnessFactor=surface.roughness,
                emissiveTexture=texture if surface.emissive else None, emissiveFactor=emissive)
        return self._materials[key]

    def _mesh(self, boxes) -> object:
        """One mesh of all faces of ``boxes``, one primitive per surface: llvmpipe pays per draw call, so a room
        of 150 faces drawn face by face rendered several times slower."""
        faces: Dict[int, List[Tuple[np.ndarray, ...]]] = {}
        surfaces: Dict[int, Surface] = {}
        for box in boxes:
            for face in range(6):
                vertices, triangles, normals, uv = _face_mesh(box, face)
                order = triangles.ravel()
                key = id(box.surface(face))
                surfaces[key] = box.surface(face)
                faces.setdefault(key, []).append((vertices[order], normals[order], uv[order]))
        primitives = [self._pyrender.Primitive(positions=np.concatenate([f[0] for f in group]),
                                               normals=np.concatenate([f[1] for f in group]),
                                               texcoord_0=np.concatenate([f[2] for f in group]),
                                               material=self._material(surfaces[key]))
                      for key, group in faces.items()]
        return self._pyrender.Mesh(primitives)

    def _light(self, light: Light):
        p = self._pyrender
        colour = np.asarray(light.colour, float)
        if light.kind == "point":
            return p.PointLight(color=colour, intensity=light.intensity), np.eye(4)
        forward = np.asarray(light.target, float) - np.asarray(light.position, float)
        forward /= np.linalg.norm(forward)
        up = np.array([0.0, 0.0, 1.0]) if abs(forward[2]) < 0.99 else np.array([1.0, 0.0, 0.0])
        right = np.cross(forward, up)
        right /= np.linalg.norm(right)
        pose = np.eye(4)
        pose[:3, :3] = np.stack([right, np.cross(right, forward), -forward], axis=1)  # lights shine along -z
        if light.kind == "directional":
            return p.DirectionalLight(color=colour, intensity=light.intensity), pose
        cone = np.radians(light.cone_deg)
        return p.SpotLight(color=colour, intensity=light.intensity, innerConeAngle=0.55 * cone,
                           outerConeAngle=cone), pose

    def _place_lights(self, position: np.ndarray) -> None:
        """Light the scene with the nearest lights of each kind; a light keeps its node (and its shadow map)
        while it stays among them."""
        def distance(index: int) -> float:
            return float(np.linalg.norm(np.asarray(self.stage.lights[index].position) - position))

        nearest = sorted(range(len(self.stage.lights)), key=distance)
        chosen = set()
        for kind in ("spot", "point", "directional"):
            chosen |= set([i for i in nearest if self.stage.lights[i].kind == kind][:LIGHTS_PER_KIND])
        for index in set(self._light_nodes) - chosen:
            self.scene.remove_node(self._light_nodes.pop(index))
        for index in chosen - set(self._light_nodes):
            light = self.stage.lights[index]
            obj, pose = self._light(light)
            pose[:3, 3] = light.position
            self._light_nodes[index] = self.scene.add(obj, pose=pose)

    def _place_walkers(self, t: float) -> None:
        for node in self._walker_nodes:
            self.scene.remove_node(node)
        boxes = [box for walker in self.stage.walkers for box in walker.boxes(t)]
        self._walker_nodes = [self.scene.add(self._mesh(boxes))]

    def pinhole(self, position: np.ndarray, rotation: np.ndarray, t: float = 0.0) -> Tuple[np.ndarray, np.ndarray]:
        """pyrender's display colour (uint8) and z-depth of the undistorted pinhole view."""
        position = np.asarray(position, float)
        pose = np.eye(4)
        pose[:3, :3] = np.asarray(rotation, float) @ CV_TO_GL
        pose[:3, 3] = position
        self.scene.set_pose(self._camera_node, pose)
        self._place_lights(position)
        if self.stage.walkers:
            self._place_walkers(t)
        flags = self._pyrender.RenderFlags.SHADOWS_SPOT if self.shadows else self._pyrender.RenderFlags.NONE
        colour, depth = self._renderer.render(self.scene, flags=flags)
        return colour, depth

    def render(self, positions: np.ndarray, rotations: np.ndarray, times: np.ndarray) -> RenderedFrame:
        """One frame, averaged over the sub-frame poses of its shutter (one pose: no motion blur); depth is the
        middle sub-frame's."""
        linear: Optional[np.ndarray] = None
        middle = len(times) // 2
        depth = None
        for k, (p, r, t) in enumerate(zip(positions, rotations, times)):
            colour, z = self.pinhole(p, r, float(t))
            frame = to_linear(colour)
            linear = frame if linear is None else linear + frame
            if k == middle:
                depth = z
        linear = linear / len(times)
        return RenderedFrame(self.warp.colour(linear), self.warp.depth(depth.astype(np.float32)))

    def close(self) -> None:
        self._renderer.delete()

    def __enter__(self) -> "WorldRenderer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
