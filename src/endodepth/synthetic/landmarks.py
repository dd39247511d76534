"""Landmarks for the CT-based evaluation: pixels of evaluation frames with their points on the CT
surface, as a person picks them (with picking noise on both sides).

A true surface point ``X`` is chosen as seen by a pixel well inside the field of view, on tissue
that is near and well lit: its z-depth is at most ``max_depth_ratio`` times the median depth of
the frame (a person does not pick landmarks in the dark far passage, where neither the video nor
a depth prediction shows the anatomy clearly). The recorded pixel is its distorted projection plus Gaussian noise (``pixel_noise_px`` per axis),
and the recorded CT point is ``X`` moved along the surface by Gaussian noise
(``surface_noise_mm`` per tangent axis) and snapped back onto the surface.
"""

from __future__ import annotations

import numpy as np
import open3d as o3d
import pandas as pd

from endodepth.camera import Camera, project_points, undistort_pixels
from endodepth.geometry import invert, transform
from endodepth.synthetic.render import cast

__all__ = ["LANDMARK_COLUMNS", "evaluation_frames", "pick_landmarks"]

LANDMARK_COLUMNS = ["frame", "landmark", "u", "v", "x_mm", "y_mm", "z_mm"]
MAX_TRIES = 10_000


def evaluation_frames(frames: int, count: int) -> np.ndarray:
    """``count`` frame indices spread evenly over a video of ``frames`` frames (ends excluded)."""
    if count > frames - 2:
        raise ValueError(f"cannot spread {count} landmark frames over a {frames}-frame video")
    return np.round(np.linspace(0, frames - 1, count + 2)[1:-1]).astype(int)


def pick_landmarks(
    rng: np.random.Generator,
    scene: o3d.t.geometry.RaycastingScene,
    camera: Camera,
    cam_from_world: np.ndarray,
    depth: np.ndarray,
    frames: np.ndarray,
    per_frame: int,
    pixel_noise_px: float,
    surface_noise_mm: float,
    max_depth_ratio: float = 2.5,
    max_radius: float = 0.6,
    min_separation_px: float = 30.0,
) -> pd.DataFrame:
    """Landmark table (columns :data:`LANDMARK_COLUMNS`) for ``frames`` of the video posed by
    ``cam_from_world: (N, 4, 4)`` with true z-depth maps ``depth: (N, H, W)`` (0 outside the
    view): ``per_frame`` landmarks per frame, pixels within ``max_radius`` times the FoV radius
    of its centre and ``min_separation_px`` apart, no deeper than ``max_depth_ratio`` times the
    frame's median depth."""
    rows = []
    for frame in frames:
        world_from_cam = invert(cam_from_world[frame])
        max_depth = max_depth_ratio * np.median(depth[frame][depth[frame] > 0])
        chosen: list[np.ndarray] = []
        for _ in range(MAX_TRIES):
            if len(chosen) == per_frame:
                break
            radius = max_radius * camera.fov_radius * np.sqrt(rng.uniform())
            angle = rng.uniform(0.0, 2.0 * np.pi)
            uv = np.asarray(camera.fov_centre) + radius * np.array([np.cos(angle), np.sin(angle)])
            if any(np.linalg.norm(uv - other) < min_separation_px for other in chosen):
                continue
            ray = np.append(undistort_pixels(uv, camera), 1.0)
            hit = cast(scene, world_from_cam[None, :3, 3], (world_from_cam[:3, :3] @ ray)[None])
            if not float(hit["t_hit"][0]) <= max_depth:
                continue
            chosen.append(uv)
            point = transform(world_from_cam, ray * float(hit["t_hit"][0]))
            seen, _ = project_points(transform(cam_from_world[frame], point)[None], camera)
            clicked = seen[0] + rng.normal(0.0, pixel_noise_px, 2)
            picked = _pick_on_surface(rng, scene, point, surface_noise_mm)
            rows.append([int(frame), len(chosen) - 1, *clicked, *picked])
        if len(chosen) < per_frame:
            raise ValueError(
                f"frame {frame}: found {len(chosen)} of {per_frame} landmark pixels within "
                f"{max_radius} FoV radii, {min_separation_px} px apart and at most "
                f"{max_depth:.1f} mm deep in {MAX_TRIES} tries; lower landmarks_per_frame or "
                "raise landmark_max_depth_ratio"
            )
    table = pd.DataFrame(rows, columns=LANDMARK_COLUMNS)
    return table.astype({"frame": "int64", "landmark": "int64"})


def _pick_on_surface(
    rng: np.random.Generator,
    scene: o3d.t.geometry.RaycastingScene,
    point: np.ndarray,
    noise_mm: float,
) -> np.ndarray:
    """``point: (3,)`` on the surface moved by tangential noise and snapped back to the surface."""
    query = o3d.core.Tensor(point[None].astype(np.float32))
    normal = scene.compute_closest_points(query)["primitive_normals"].numpy()[0].astype(np.float64)
    tangent = np.linalg.svd(normal[None])[2][1:]
    moved = point + rng.normal(0.0, noise_mm, 2) @ tangent
    snapped = scene.compute_closest_points(o3d.core.Tensor(moved[None].astype(np.float32)))
    return snapped["points"].numpy()[0].astype(np.float64)
