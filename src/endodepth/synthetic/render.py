"""Ray casting of the cavity through the distorted endoscope, lit by a point light at the camera.

Rays go through the raw (distorted) pixel grid (:func:`endodepth.camera.pixel_rays`), so the
lens distortion is exact. Shading is Lambertian plus a Blinn-Phong highlight; with the light at
the camera the half vector is the view direction, so both terms depend on ``cos = |n . v|``:

    radiance = emission(angle to the optical axis) / distance^2
               * (albedo * cos + specular * cos^shininess)

With a micro-relief (``slopes``, see :func:`endodepth.synthetic.texture.make_slopes`) the
highlight uses the tilted normal, which breaks it into small glints. The inverse-square falloff
and the highlights move with the camera, so photometric constancy
between frames does not hold, as in real endoscopy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d

from endodepth.camera import Camera, fov_mask, pixel_rays
from endodepth.geometry import backproject, invert
from endodepth.synthetic.anatomy import Anatomy
from endodepth.synthetic.texture import Texture

__all__ = [
    "Light",
    "RenderedView",
    "Renderer",
    "cast",
    "make_scene",
    "pinhole_depth",
    "vertex_normals",
]


@dataclass(frozen=True)
class Light:
    """Point light at the camera: ``emission_exponent`` m of the ``cos^m`` beam profile around
    the optical axis, ``specular`` strength and ``shininess`` of the wet-tissue highlight."""

    emission_exponent: float = 1.5
    specular: float = 0.6
    shininess: float = 30.0


@dataclass(frozen=True)
class RenderedView:
    """``radiance: (H, W, 3)`` linear, float32; ``depth: (H, W)`` z-depth mm, float32, 0 where
    no surface is hit or outside the field of view."""

    radiance: np.ndarray
    depth: np.ndarray


def make_scene(vertices: np.ndarray, triangles: np.ndarray) -> o3d.t.geometry.RaycastingScene:
    """Open3D ray casting scene of one triangle mesh (``vertices: (V, 3)``, ``triangles: (T, 3)``)."""
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(np.ascontiguousarray(vertices, dtype=np.float32)),
        o3d.core.Tensor(np.ascontiguousarray(triangles, dtype=np.uint32)),
    )
    return scene


def cast(
    scene: o3d.t.geometry.RaycastingScene, origins: np.ndarray, directions: np.ndarray
) -> dict[str, np.ndarray]:
    """Cast rays ``origins, directions: (N, 3)``; returns ``t_hit: (N,)`` (in units of the
    direction's length, inf on a miss), ``primitive_ids: (N,)``, ``primitive_uvs: (N, 2)``."""
    rays = np.concatenate([origins, directions], axis=1).astype(np.float32)
    result = scene.cast_rays(o3d.core.Tensor(rays), nthreads=1)
    return {key: result[key].numpy() for key in ("t_hit", "primitive_ids", "primitive_uvs")}


def pinhole_depth(
    scene: o3d.t.geometry.RaycastingScene,
    K: np.ndarray,
    cam_from_world: np.ndarray,
    height: int,
    width: int,
) -> np.ndarray:
    """z-depth ``(height, width)`` float64 of ``scene`` seen from ``cam_from_world: (4, 4)`` by
    a pinhole camera ``K: (3, 3)`` (no distortion), rays through the OpenCV pixel centres; inf
    where no surface is hit."""
    world_from_cam = invert(cam_from_world)
    rays_cam = backproject(np.ones((height, width)), K).reshape(-1, 3)  # z = 1: t is z-depth
    directions = rays_cam @ world_from_cam[:3, :3].T
    origins = np.broadcast_to(world_from_cam[:3, 3], directions.shape)
    depth = cast(scene, origins, directions)["t_hit"].astype(np.float64)
    return depth.reshape(height, width)


def vertex_normals(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals ``(V, 3)``, oriented as the triangles' winding."""
    corners = vertices[triangles]
    face = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    normals = np.zeros_like(vertices)
    for k in range(3):
        np.add.at(normals, triangles[:, k], face)
    return normals / np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)


class Renderer:
    """Renders views of one textured cavity through one endoscope camera."""

    def __init__(
        self,
        anatomy: Anatomy,
        texture: Texture,
        camera: Camera,
        light: Light,
        slopes: Texture | None = None,
    ) -> None:
        self.anatomy, self.texture, self.camera, self.light = anatomy, texture, camera, light
        self.slopes = slopes
        self.scene = make_scene(anatomy.vertices, anatomy.triangles)
        self.normals = vertex_normals(anatomy.vertices, anatomy.triangles)
        self.rays = pixel_rays(camera)  # HxWx3, z = 1
        self.ray_length = np.linalg.norm(self.rays, axis=-1)
        neighbour = np.diff(self.rays[..., :2], axis=1, append=self.rays[:, -2:-1, :2])
        self.pixel_angle = np.abs(neighbour[..., 0]) / self.ray_length**2
        self.inside = fov_mask(camera)

    def render(self, cam_from_world: np.ndarray) -> RenderedView:
        """Radiance and z-depth of the view from ``cam_from_world: (4, 4)``."""
        height, width = self.inside.shape
        world_from_cam = invert(cam_from_world)
        rays = self.rays[self.inside]
        directions = rays @ world_from_cam[:3, :3].T
        origins = np.broadcast_to(world_from_cam[:3, 3], directions.shape)
        hit = cast(self.scene, origins, directions)
        valid = np.isfinite(hit["t_hit"])
        ids = np.where(valid, hit["primitive_ids"], 0).astype(np.int64)
        weights = np.concatenate(
            [1.0 - hit["primitive_uvs"].sum(axis=1, keepdims=True), hit["primitive_uvs"]], axis=1
        )
        z = np.where(valid, hit["t_hit"], 0.0)
        normal = np.einsum("nk,nkc->nc", weights, self.normals[self.anatomy.triangles[ids]])
        normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-12)
        length = np.linalg.norm(rays, axis=1)
        view = directions / length[:, None]
        cos = np.clip(np.abs(np.einsum("nc,nc->n", normal, view)), 0.0, 1.0)
        distance = np.maximum(z * length, 1e-3)
        st = np.einsum("nk,nkc->nc", weights, self.anatomy.corner_st[ids])
        footprint = distance * self.pixel_angle[self.inside] / np.maximum(cos, 0.1)
        albedo = self.texture.sample(st[:, 0], st[:, 1], footprint)
        emission = (1.0 / length) ** self.light.emission_exponent / distance**2
        specular = self.light.specular * self._glint_cos(normal, view, st, footprint, cos) ** (
            self.light.shininess
        )
        shade = emission[:, None] * (albedo * cos[:, None] + specular[:, None])
        radiance = np.zeros((height, width, 3), dtype=np.float32)
        depth = np.zeros((height, width), dtype=np.float32)
        radiance[self.inside] = np.where(valid[:, None], shade, 0.0)
        depth[self.inside] = z
        return RenderedView(radiance=radiance, depth=depth)

    def _glint_cos(
        self,
        normal: np.ndarray,
        view: np.ndarray,
        st: np.ndarray,
        footprint: np.ndarray,
        cos: np.ndarray,
    ) -> np.ndarray:
        """``|n' . v|`` ``(N,)`` with the normals ``n'`` tilted by the micro-relief (``slopes``)
        along the centreline tangent and around it; ``cos`` itself without micro-relief."""
        if self.slopes is None:
            return cos
        slope = self.slopes.sample(st[:, 0], st[:, 1], footprint)
        anatomy = self.anatomy
        along = np.stack(
            [np.interp(st[:, 0], anatomy.s, anatomy.tangent[:, k]) for k in range(3)], -1
        )
        along -= np.einsum("nc,nc->n", along, normal)[:, None] * normal
        along /= np.maximum(np.linalg.norm(along, axis=1, keepdims=True), 1e-12)
        around = np.cross(normal, along)
        tilted = normal + slope[:, :1] * along + slope[:, 1:] * around
        tilted /= np.linalg.norm(tilted, axis=1, keepdims=True)
        return np.clip(np.abs(np.einsum("nc,nc->n", tilted, view)), 0.0, 1.0)
