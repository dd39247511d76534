"""Cavity anatomy: a closed, bent tube mesh in millimetres (the patient's CT surface), sinus- or
colon-like.

The cavity is swept along a smooth centreline ``c(s)`` (``s`` = arc length, mm) with a
rotation-minimising frame ``(normal, binormal)``; the wall lies at radius ``r(s, theta)``.
Sinus-like (``sinus``, the test patients' kind): a narrow passage that narrows and widens, is
elliptic, and carries folds (ridges across the passage) and bumps. Colon-like (``colon``): a
wider tube with a rounded-triangular cross-section (the three taeniae) and regular haustral
folds, crescents between the taeniae every 6-10 mm, with few small bumps.
Both ends taper and are closed by caps, so the mesh is watertight. Triangle normals point into
the cavity (towards the endoscope). Every vertex keeps its surface coordinates ``(s, theta)``,
which index the tissue texture.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ANATOMIES", "Anatomy", "make_anatomy", "smooth_signal", "write_ply"]

ANATOMIES = ("sinus", "colon")
"""Kinds of cavity :func:`make_anatomy` makes."""


@dataclass(frozen=True)
class Anatomy:
    """A cavity mesh with its construction frame.

    ``vertices: (V, 3)`` mm, ``triangles: (T, 3)`` int, ``corner_st: (T, 3, 2)`` surface
    coordinates (s mm, theta rad, unwrapped per triangle across the seam) of each corner;
    ``centreline: (S, 3)``, ``tangent, normal, binormal: (S, 3)`` at arc lengths ``s: (S,)``;
    ``min_radius: (S,)`` the smallest wall radius of each ring (mm).
    """

    vertices: np.ndarray
    triangles: np.ndarray
    corner_st: np.ndarray
    s: np.ndarray
    centreline: np.ndarray
    tangent: np.ndarray
    normal: np.ndarray
    binormal: np.ndarray
    min_radius: np.ndarray

    @property
    def length(self) -> float:
        """Centreline length in mm."""
        return float(self.s[-1])

    def frame_at(self, s: np.ndarray) -> tuple[np.ndarray, ...]:
        """Centreline point, tangent, normal, binormal ``(N, 3)`` at arc lengths ``s: (N,)``."""
        arrays = (self.centreline, self.tangent, self.normal, self.binormal)
        return tuple(
            np.stack([np.interp(s, self.s, a[:, k]) for k in range(3)], axis=-1) for a in arrays
        )


def smooth_signal(
    rng: np.random.Generator, x: np.ndarray, period_range: tuple[float, float], terms: int = 3
) -> np.ndarray:
    """A smooth random signal of ``x: (N,)`` in about [-1, 1]: a sum of ``terms`` sinusoids with
    periods drawn from ``period_range`` and random phases."""
    periods = rng.uniform(*period_range, size=terms)
    phases = rng.uniform(0.0, 2.0 * np.pi, size=terms)
    weights = rng.uniform(0.5, 1.0, size=terms)
    waves = np.sin(2.0 * np.pi * x[:, None] / periods + phases) * weights
    return waves.sum(axis=1) / weights.sum()


def _centreline(
    rng: np.random.Generator, s: np.ndarray, max_bend_rad: float
) -> tuple[np.ndarray, ...]:
    """Bent centreline with a rotation-minimising frame; curvature radius stays above ~20 mm."""
    yaw = max_bend_rad * smooth_signal(rng, s, (70.0, 160.0))
    pitch = 0.6 * max_bend_rad * smooth_signal(rng, s, (70.0, 160.0))
    tangent = np.stack(
        [np.sin(yaw) * np.cos(pitch), np.sin(pitch), np.cos(yaw) * np.cos(pitch)], axis=-1
    )
    step = np.diff(s, prepend=s[0])
    centreline = np.cumsum(tangent * step[:, None], axis=0)
    normal = np.empty_like(tangent)
    reference = np.array([0.0, 1.0, 0.0]) - tangent[0] * tangent[0, 1]
    normal[0] = reference / np.linalg.norm(reference)
    for i in range(1, len(s)):
        projected = normal[i - 1] - np.dot(normal[i - 1], tangent[i]) * tangent[i]
        normal[i] = projected / np.linalg.norm(projected)
    binormal = np.cross(tangent, normal)
    return centreline, tangent, normal, binormal


def _wall_radius(
    rng: np.random.Generator, s: np.ndarray, theta: np.ndarray, length: float
) -> np.ndarray:
    """Wall radius ``(S, A)`` mm on the grid of arc lengths ``s: (S,)`` and angles ``theta: (A,)``."""
    ss, tt = np.meshgrid(s, theta, indexing="ij")
    base = 5.2 + 2.3 * smooth_signal(rng, s, (25.0, 70.0), terms=4)
    ellipticity = 0.12 + 0.12 * (1.0 + smooth_signal(rng, s, (40.0, 90.0))) / 2.0
    axis_angle = np.pi * smooth_signal(rng, s, (60.0, 140.0))
    radius = base[:, None] * (1.0 + ellipticity[:, None] * np.cos(2.0 * (tt - axis_angle[:, None])))
    for centre in rng.uniform(8.0, length - 8.0, size=rng.integers(6, 10)):
        width = rng.uniform(1.2, 2.8)
        depth = rng.uniform(0.15, 0.32)
        side = rng.uniform(0.0, 2.0 * np.pi)
        extent = rng.uniform(0.5, 2.0)
        around = ((1.0 + np.cos(tt - side)) / 2.0) ** extent
        radius *= 1.0 - depth * around * np.exp(-0.5 * ((ss - centre) / width) ** 2)
    mean_radius = base.mean()
    for _ in range(rng.integers(60, 100)):
        centre_s, centre_t = rng.uniform(0.0, length), rng.uniform(0.0, 2.0 * np.pi)
        size = rng.uniform(0.8, 2.5)
        height = rng.uniform(-0.6, 0.4) * size
        arc = mean_radius * (np.angle(np.exp(1j * (tt - centre_t))))
        radius += height * np.exp(-0.5 * (((ss - centre_s) ** 2 + arc**2) / size**2))
    radius += 0.06 * rng.standard_normal(radius.shape)
    radius = np.maximum(radius, 3.0)
    taper = np.clip(np.minimum(s, length - s) / 8.0, 0.0, 1.0)
    return radius * (0.35 + 0.65 * np.sin(0.5 * np.pi * taper) ** 0.5)[:, None]


def _colon_radius(
    rng: np.random.Generator, s: np.ndarray, theta: np.ndarray, length: float
) -> np.ndarray:
    """Colon-like wall radius ``(S, A)`` mm: a 9-12 mm tube, rounded-triangular (three taeniae
    at ``theta0 + k 2 pi / 3``), with haustral folds between the taeniae every 6-10 mm."""
    ss, tt = np.meshgrid(s, theta, indexing="ij")
    base = rng.uniform(9.0, 12.0) * (1.0 + 0.12 * smooth_signal(rng, s, (40.0, 90.0)))
    taeniae = rng.uniform(0.0, 2.0 * np.pi / 3.0)
    triangle = rng.uniform(0.06, 0.12)
    radius = base[:, None] * (1.0 - triangle * np.cos(3.0 * (tt - taeniae)))
    centre = rng.uniform(6.0, 10.0)
    while centre < length - 6.0:
        width = rng.uniform(0.9, 1.6)
        depth = rng.uniform(0.18, 0.32)
        between = np.sin(1.5 * (tt - taeniae)) ** 2  # 0 at the taeniae, 1 between them
        radius *= 1.0 - depth * between * np.exp(-0.5 * ((ss - centre) / width) ** 2)
        centre += rng.uniform(6.0, 10.0)
    mean_radius = base.mean()
    for _ in range(rng.integers(15, 30)):
        centre_s, centre_t = rng.uniform(0.0, length), rng.uniform(0.0, 2.0 * np.pi)
        size = rng.uniform(0.6, 1.5)
        arc = mean_radius * (np.angle(np.exp(1j * (tt - centre_t))))
        radius += (
            rng.uniform(-0.3, 0.3)
            * size
            * np.exp(-0.5 * (((ss - centre_s) ** 2 + arc**2) / size**2))
        )
    radius += 0.04 * rng.standard_normal(radius.shape)
    radius = np.maximum(radius, 4.0)
    taper = np.clip(np.minimum(s, length - s) / 10.0, 0.0, 1.0)
    return radius * (0.35 + 0.65 * np.sin(0.5 * np.pi * taper) ** 0.5)[:, None]


def _tube_mesh(rings: int, around: int) -> np.ndarray:
    """Triangles ``(T, 3)`` of a ``rings x around`` vertex grid, wrapped around, plus two cap
    fans to vertices ``rings * around`` (start) and ``rings * around + 1`` (end)."""
    i, j = np.meshgrid(np.arange(rings - 1), np.arange(around), indexing="ij")
    a = i * around + j
    b = i * around + (j + 1) % around
    c = (i + 1) * around + j
    d = (i + 1) * around + (j + 1) % around
    quads = np.concatenate(
        [np.stack([a, c, b], -1).reshape(-1, 3), np.stack([b, c, d], -1).reshape(-1, 3)]
    )
    ring = np.arange(around)
    start = np.stack([np.full(around, rings * around), ring, (ring + 1) % around], -1)
    last = (rings - 1) * around
    end = np.stack(
        [np.full(around, rings * around + 1), last + (ring + 1) % around, last + ring], -1
    )
    return np.concatenate([quads, start, end])


def make_anatomy(
    rng: np.random.Generator,
    length_range: tuple[float, float] = (115.0, 140.0),
    ring_spacing_mm: float = 0.28,
    around: int = 112,
    kind: str = "sinus",
) -> Anatomy:
    """Random cavity of ``kind`` (:data:`ANATOMIES`; about ``2 * rings * around`` triangles,
    100k+ by default)."""
    if kind not in ANATOMIES:
        raise ValueError(f"anatomy {kind!r}: use one of {list(ANATOMIES)}")
    length = float(rng.uniform(*length_range))
    rings = int(round(length / ring_spacing_mm)) + 1
    s = np.linspace(0.0, length, rings)
    theta = np.arange(around) * (2.0 * np.pi / around)
    centreline, tangent, normal, binormal = _centreline(rng, s, rng.uniform(0.35, 0.6))
    wall = _wall_radius if kind == "sinus" else _colon_radius
    radius = wall(rng, s, theta, length)
    direction = (
        np.cos(theta)[None, :, None] * normal[:, None, :]
        + np.sin(theta)[None, :, None] * binormal[:, None, :]
    )
    wall = centreline[:, None, :] + radius[..., None] * direction
    vertices = np.concatenate([wall.reshape(-1, 3), centreline[[0, -1]]])
    triangles = _tube_mesh(rings, around)
    vertex_st = np.concatenate(
        [
            np.stack(np.meshgrid(s, theta, indexing="ij"), -1).reshape(-1, 2),
            [[s[0], np.nan], [s[-1], np.nan]],
        ]
    )
    return Anatomy(
        vertices=vertices,
        triangles=triangles.astype(np.int32),
        corner_st=_corner_st(vertex_st, triangles),
        s=s,
        centreline=centreline,
        tangent=tangent,
        normal=normal,
        binormal=binormal,
        min_radius=radius.min(axis=1),
    )


def _corner_st(vertex_st: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Per-corner ``(s, theta)`` ``(T, 3, 2)``, theta unwrapped within each triangle; a cap
    centre takes the mean angle of its two ring corners."""
    corner = vertex_st[triangles].copy()
    theta = corner[..., 1]
    finite = np.isfinite(theta)
    reference = np.where(finite[:, 0], theta[:, 0], theta[:, 1])[:, None]
    theta = np.where(finite, reference + np.angle(np.exp(1j * (theta - reference))), np.nan)
    centre_theta = np.nanmean(theta, axis=1, keepdims=True)
    corner[..., 1] = np.where(finite, theta, centre_theta)
    return corner


def write_ply(path: str, vertices: np.ndarray, triangles: np.ndarray) -> None:
    """Binary little-endian PLY (float32 vertices in mm, int32 faces), byte-deterministic."""
    header = (
        "ply\nformat binary_little_endian 1.0\n"
        "comment endodepth synthetic cavity, millimetres, normals point into the cavity\n"
        f"element vertex {len(vertices)}\nproperty float x\nproperty float y\nproperty float z\n"
        f"element face {len(triangles)}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    faces = np.empty(len(triangles), dtype=[("n", "u1"), ("v", "<i4", (3,))])
    faces["n"] = 3
    faces["v"] = triangles
    with open(path, "wb") as handle:
        handle.write(header.encode("ascii"))
        handle.write(np.ascontiguousarray(vertices, dtype="<f4").tobytes())
        handle.write(faces.tobytes())
