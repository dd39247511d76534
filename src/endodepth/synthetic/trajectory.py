"""Endoscope trajectory: mostly forward along the passage, at varying speed, with smooth yaw,
pitch and roll, kept near the centreline so that the camera never touches the wall."""

from __future__ import annotations

import numpy as np

from endodepth.geometry import make_pose
from endodepth.synthetic.anatomy import Anatomy, smooth_signal

__all__ = ["look_rotation", "make_trajectory"]


def look_rotation(forward: np.ndarray, up: np.ndarray) -> np.ndarray:
    """``cam_from_world`` rotations ``(N, 3, 3)`` of cameras looking along ``forward: (N, 3)``
    with image "up" (-y in OpenCV) towards ``up: (N, 3)``; rows are the camera axes x, y, z."""
    z = forward / np.linalg.norm(forward, axis=1, keepdims=True)
    x = np.cross(-up, z)
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1)


def _rotate(vectors: np.ndarray, axes: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Rodrigues rotation of ``vectors: (N, 3)`` about unit ``axes: (N, 3)`` by ``angles: (N,)``."""
    cos, sin = np.cos(angles)[:, None], np.sin(angles)[:, None]
    along = np.einsum("nc,nc->n", axes, vectors)[:, None] * axes
    return vectors * cos + np.cross(axes, vectors) * sin + along * (1.0 - cos)


def make_trajectory(
    rng: np.random.Generator,
    anatomy: Anatomy,
    frames: int,
    mean_step_mm: float = 0.15,
    start_mm: float = 14.0,
    look_ahead_mm: float = 7.0,
    max_offset: float = 0.22,
    max_turn_deg: float = 10.0,
    max_roll_deg: float = 30.0,
    round_trip: bool = False,
) -> np.ndarray:
    """``cam_from_world: (frames, 4, 4)`` of a smooth endoscope path through ``anatomy``.

    The arc-length speed varies smoothly between about 0.15 and 2 times ``mean_step_mm`` per
    frame; the camera sits within ``max_offset`` times the local narrowest radius of the
    centreline and looks at the centreline ``look_ahead_mm`` ahead, turned by up to
    ``max_turn_deg`` (yaw, pitch) and rolled by up to ``max_roll_deg``.

    ``round_trip``: the first half of the frames goes in, the second half comes back out along
    the same arc lengths, still looking ahead (as a scope is withdrawn), with its own offsets,
    turns and roll: the way back sees the tissue of the way in again from other poses, far
    apart in frame order (a loop for SfM, ``bench/experiments/loop_matching.py``).
    """
    t = np.arange(frames, dtype=np.float64)
    leg = t[: (frames + 1) // 2] if round_trip else t
    speed = 1.0 + 0.8 * smooth_signal(rng, leg, (25.0, 70.0))
    speed = np.maximum(speed + 0.3 * smooth_signal(rng, leg, (8, 20)), 0.15)
    step = mean_step_mm * speed / speed.mean()
    s = start_mm + np.concatenate([[0.0], np.cumsum(step[:-1])])
    if round_trip:
        s = s[np.minimum(t, frames - 1 - t).astype(np.int64)]
    if s.max() + look_ahead_mm + 20.0 > anatomy.length:
        raise ValueError(
            f"trajectory of {s.max() - s[0]:.0f} mm does not fit the {anatomy.length:.0f} mm cavity;"
            " lower synthetic.frames or the step"
        )
    centre, tangent, normal, binormal = anatomy.frame_at(s)
    window = np.array([np.interp(s + d, anatomy.s, anatomy.min_radius) for d in (-3, 0, 3)])
    clearance = window.min(axis=0)
    offset_angle = 2.0 * np.pi * smooth_signal(rng, t, (60.0, 150.0))
    offset = max_offset * clearance * (0.5 + 0.5 * smooth_signal(rng, t, (30.0, 80.0)))
    direction = np.cos(offset_angle)[:, None] * normal + np.sin(offset_angle)[:, None] * binormal
    position = centre + offset[:, None] * direction
    target = anatomy.frame_at(s + look_ahead_mm)[0]
    forward = target - position
    forward /= np.linalg.norm(forward, axis=1, keepdims=True)
    turn = np.radians(max_turn_deg)
    forward = _rotate(forward, normal, turn * smooth_signal(rng, t, (30.0, 90.0)))
    forward = _rotate(forward, binormal, turn * smooth_signal(rng, t, (30.0, 90.0)))
    roll = np.radians(max_roll_deg) * smooth_signal(rng, t, (50.0, 150.0))
    up = _rotate(normal, forward, roll)
    rotations = look_rotation(forward, up - np.einsum("nc,nc->n", up, forward)[:, None] * forward)
    return np.stack([make_pose(r, -r @ p) for r, p in zip(rotations, position, strict=True)])
