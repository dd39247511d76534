"""IMLOP similarity registration with a hard bound around the initial alignment.

Iterative Most Likely Oriented Point (Billings and Taylor, MICCAI 2014), modified as in the
paper's "Experiment Setup" to estimate a similarity ``y ~ s R x + t`` whose rotation, scale and
centroid stay inside a region around the initial alignment. Position noise is isotropic
Gaussian (variance ``sigma2``), orientation noise von Mises-Fisher (concentration ``kappa``).
The algorithm and its defaults are documented in docs/evaluation.md.

Conventions: source normals point toward the camera, surface face normals toward the cavity
(air side), so that matched normals agree in sign. Units are those of the surface (mm for CT).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from endodepth.geometry import matrix_from_quaternion, rotation_angle_deg
from endodepth.options import StageOptions

__all__ = [
    "ImlopOptions",
    "ImlopResult",
    "Similarity",
    "Surface",
    "best_rotation_in_cap",
    "closest_point_on_triangle",
    "register",
]

CHI2_3DOF_MEDIAN = 2.366
"""Median of the chi-square distribution with 3 degrees of freedom (robust sigma2 estimate)."""


@dataclass(frozen=True)
class Similarity:
    """Similarity ``y = scale * rotation @ x + translation`` (from the source frame to the surface)."""

    scale: float
    rotation: np.ndarray
    translation: np.ndarray

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Map ``points: (N, 3)`` to ``(N, 3)``."""
        return self.scale * points @ self.rotation.T + self.translation

    def matrix(self) -> np.ndarray:
        """4x4 matrix ``[[s R, t], [0, 1]]``."""
        matrix = np.eye(4)
        matrix[:3, :3] = self.scale * self.rotation
        matrix[:3, 3] = self.translation
        return matrix

    @classmethod
    def from_matrix(cls, matrix: np.ndarray) -> Similarity:
        """Split a 4x4 ``[[s R, t], [0, 1]]`` with ``s > 0`` into its parts."""
        scale = float(np.cbrt(np.linalg.det(matrix[:3, :3])))
        return cls(scale, matrix[:3, :3] / scale, matrix[:3, 3].copy())


@dataclass(frozen=True)
class ImlopOptions(StageOptions):
    """Options of :func:`register` (config section ``imlop``, see the schema)."""

    section: ClassVar[str] = "imlop"

    theta_max_deg: float = 15.0
    """Largest rotation away from the initial rotation, degrees."""
    scale_bound: float = 0.25
    """Scale stays in ``[s0 (1 - a), s0 (1 + a)]`` with ``a = scale_bound``."""
    translation_bound_mm: float = 5.0
    """The transformed cloud centroid stays within this distance of its initial place."""
    max_iterations: int = 100
    outlier_chi2: float = 14.16
    """A match is an outlier when ``d^2 > outlier_chi2 * sigma2`` (chi-square 3 dof, 99.73 %)."""
    outlier_angle_sd: float = 3.0
    """... or when its normal angle exceeds this many circular standard deviations."""
    min_sigma_mm: float = 0.01
    """Floor of the position noise sigma (keeps ``1 / sigma2`` finite on noise-free data)."""
    max_kappa: float = 1e5
    displacement_tol: float = 0.02
    """Stop when no point moves more than this times the match noise sigma ..."""
    converged_iterations: int = 2
    """... in this many consecutive iterations."""
    m_step_rounds: int = 3
    """Alternations of centroid, rotation and scale inside one M step."""
    max_extrapolation: float = 10.0
    """Besl-McKay acceleration: when two successive updates point the same way, extrapolate
    the geometric series of updates, by at most this many update lengths (0: off)."""
    match_neighbours: int = 16
    """Triangles (nearest centroids around the closest triangle) searched by each match."""


@dataclass(frozen=True)
class ImlopResult:
    """Outcome of :func:`register`."""

    similarity: Similarity
    iterations: int
    converged: bool
    rotation_bound_active: bool
    scale_bound_active: bool
    translation_bound_active: bool
    sigma2: float
    kappa: float
    inliers: np.ndarray
    """``(N,)`` bool, inlier flags of the last match."""

    @property
    def scale(self) -> float:
        return self.similarity.scale

    @property
    def rotation(self) -> np.ndarray:
        return self.similarity.rotation

    @property
    def translation(self) -> np.ndarray:
        return self.similarity.translation

    @property
    def bound_active(self) -> bool:
        """Whether any of the three bounds holds the solution."""
        return (
            self.rotation_bound_active or self.scale_bound_active or self.translation_bound_active
        )

    @property
    def inlier_fraction(self) -> float:
        return float(self.inliers.mean())


def closest_point_on_triangle(
    p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray
) -> np.ndarray:
    """Closest points on triangles ``(a, b, c)`` to ``p``, all ``(M, 3)`` (Ericson 2005, 5.1.5).

    The point is ``a + v ab + w ac`` with the barycentric weights of :func:`_closest_weights`.
    """
    ab, ac = b - a, c - a
    v, w = _closest_weights(p - a, ab, ac, _dot(ab, ab), _dot(ab, ac), _dot(ac, ac))
    return a + v[:, None] * ab + w[:, None] * ac


def _closest_weights(
    ap: np.ndarray,
    ab: np.ndarray,
    ac: np.ndarray,
    ab_ab: np.ndarray,
    ab_ac: np.ndarray,
    ac_ac: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Weights ``(v, w)``, each ``(M,)``, of ``ab`` and ``ac`` at the closest point to ``a + ap``.

    ``ap, ab, ac: (M, 3)`` (``p - a``, ``b - a``, ``c - a``) and their Gram entries ``(M,)``.
    Vectorised Voronoi-region test of Ericson (2005, 5.1.5): vertex, edge or face region,
    the first that holds wins.
    """
    d1, d2 = _dot(ab, ap), _dot(ac, ap)
    d3, d4 = d1 - ab_ab, d2 - ab_ac  # ab . bp, ac . bp
    d5, d6 = d1 - ab_ac, d2 - ac_ac  # ab . cp, ac . cp
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        on_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        denominator = va + vb + vc
        regions = [
            (d1 <= 0) & (d2 <= 0),
            (d3 >= 0) & (d4 <= d3),
            (vc <= 0) & (d1 >= 0) & (d3 <= 0),
            (d6 >= 0) & (d5 <= d6),
            (vb <= 0) & (d2 >= 0) & (d6 <= 0),
            (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0),
        ]
        zero = np.zeros_like(d1)
        v = np.select(
            regions, [zero, 1.0, d1 / (d1 - d3), zero, zero, 1.0 - on_bc], vb / denominator
        )
        w = np.select(regions, [zero, zero, zero, 1.0, d2 / (d2 - d6), on_bc], vc / denominator)
    return v, w


def _first_minimum_per_run(keys: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Index of the first smallest of ``values`` in each run of equal ``keys`` (sorted ascending,
    as ``np.nonzero`` gives rows), NaN ignored unless a run holds nothing else."""
    starts = np.flatnonzero(np.r_[True, keys[1:] != keys[:-1]])
    minima = np.fmin.reduceat(values, starts)
    run = np.repeat(np.arange(len(starts)), np.diff(np.r_[starts, len(keys)]))
    at_minimum = np.flatnonzero((values == minima[run]) | np.isnan(minima[run]))
    runs = run[at_minimum]
    return at_minimum[np.r_[True, runs[1:] != runs[:-1]]]


def _match_cost(
    alignment: np.ndarray, squared_distance: np.ndarray, sigma2: float, kappa: float
) -> np.ndarray:
    """``kappa (1 - m . n) + ||y - p||^2 / (2 sigma2)`` from ``m . n`` and ``||y - p||^2``."""
    return kappa * (1.0 - alignment) + squared_distance / (2 * sigma2)


def _dot(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Row-wise dot products of ``(M, 3)`` arrays."""
    return np.einsum("ij,ij->i", x, y)


class Surface:
    """Triangle mesh for exact closest-point queries (Open3D ``RaycastingScene``).

    ``vertices: (V, 3)``, ``triangles: (F, 3)``; face normals follow the winding
    (right hand) and must point toward the cavity (air side).
    """

    def __init__(self, vertices: np.ndarray, triangles: np.ndarray, threads: int = 1) -> None:
        self.vertices = np.asarray(vertices, dtype=np.float64)
        self.triangles = np.asarray(triangles, dtype=np.int64)
        if self.vertices.ndim != 2 or self.vertices.shape[1] != 3 or len(self.triangles) == 0:
            raise ValueError(
                f"Surface needs vertices (V, 3) and triangles (F, 3), got {self.vertices.shape} "
                f"and {self.triangles.shape}"
            )
        corners = self.vertices[self.triangles]
        normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
        lengths = np.linalg.norm(normals, axis=1, keepdims=True)
        self.face_normals = normals / np.where(lengths > 0, lengths, 1.0)
        self.threads = threads
        self._scene = o3d.t.geometry.RaycastingScene(nthreads=threads)
        self._scene.add_triangles(
            o3d.core.Tensor(self.vertices.astype(np.float32)),
            o3d.core.Tensor(self.triangles.astype(np.uint32)),
        )
        ab, ac = corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]
        gram = np.stack([_dot(ab, ab), _dot(ab, ac), _dot(ac, ac)], axis=1)
        self._centroids = corners.mean(axis=1)
        radii = np.linalg.norm(corners - self._centroids[:, None], axis=2).max(axis=1)
        # one row per triangle, so that a match gathers each candidate once: for the lower
        # bound (float32 centroid, normal, radius, padding) and for the exact score (float64
        # corner a, edges ab and ac, their Gram entries, normal)
        self._bounds32 = np.concatenate(
            [
                self._centroids,
                self.face_normals,
                radii[:, None] * (1 + 1e-5) + 1e-6,
                np.zeros((len(radii), 1)),
            ],
            axis=1,
        ).astype(np.float32)
        self._exact = np.concatenate([corners[:, 0], ab, ac, gram, self.face_normals], axis=1)
        self._centroid_tree = cKDTree(self._centroids)
        self._near: dict[int, np.ndarray] = {}

    def flipped(self) -> Surface:
        """The same surface with reversed winding (face normals negated)."""
        return Surface(self.vertices, self.triangles[:, ::-1], self.threads)

    def closest(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Closest surface points ``(N, 3)`` and their triangle ids ``(N,)`` of ``points: (N, 3)``."""
        query = o3d.core.Tensor(np.ascontiguousarray(points, dtype=np.float32))
        answer = self._scene.compute_closest_points(query, nthreads=self.threads)
        closest = answer["points"].numpy().astype(np.float64)
        return closest, answer["primitive_ids"].numpy().astype(np.int64)

    def oriented_match(
        self,
        points: np.ndarray,
        normals: np.ndarray,
        sigma2: float,
        kappa: float,
        neighbours: int = 16,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Most likely oriented surface points ``(N, 3)`` and triangle ids ``(N,)``.

        Minimises ``kappa (1 - m . n) + ||y - p||^2 / (2 sigma2)`` over surface points ``y``
        with face normal ``m`` for each of ``points, normals: (N, 3)``. The face normal is
        constant per triangle, so the best point of a triangle is its closest point. The
        search starts from the exact closest point (Open3D) and covers the ``neighbours``
        triangles whose centroids are nearest to the closest triangle's (a table filled lazily
        from a KD-tree); a candidate is scored exactly only when a lower bound of its cost
        (its normal term plus the larger of the distances to its plane and to its centroid
        less its radius) beats the best so far. The iterations of :func:`register` carry the
        search further. With ``kappa = 0`` it is the closest point.
        """
        closest, triangle_ids = self.closest(points)
        if kappa <= 0:
            return closest, triangle_ids
        alignment = _dot(self.face_normals[triangle_ids], normals)
        best = _match_cost(alignment, _dot(closest - points, closest - points), sigma2, kappa)
        near = self._near_triangles(triangle_ids, min(neighbours, len(self.triangles)))  # NxK
        # lower bound of each candidate's cost, in float32 (rounding is far below the margin):
        # the distance to a triangle is at least that to its plane and that to its centroid
        # less its radius
        normals32, points32 = normals.astype(np.float32), points.astype(np.float32)
        near_bounds = self._bounds32[near]  # NxKx8
        offsets = near_bounds[..., 0:3] - points32[:, None]
        gap = np.sqrt(np.einsum("nkc,nkc->nk", offsets, offsets)) - near_bounds[..., 6]
        plane = np.abs(np.einsum("nkc,nkc->nk", offsets, near_bounds[..., 3:6]))
        alignment = np.einsum("nkc,nc->nk", near_bounds[..., 3:6], normals32)
        bound = _match_cost(alignment, np.maximum(gap, plane) ** 2, sigma2, kappa)
        rows, columns = np.nonzero(bound < best[:, None] * (1 + 1e-4) + 1e-6)
        if len(rows) == 0:
            return closest, triangle_ids
        candidates = near[rows, columns]
        exact = self._exact[candidates]  # Mx15
        ap, ab, ac = points[rows] - exact[:, 0:3], exact[:, 3:6], exact[:, 6:9]
        v, w = _closest_weights(ap, ab, ac, exact[:, 9], exact[:, 10], exact[:, 11])
        offsets = v[:, None] * ab + w[:, None] * ac - ap  # candidate point minus the point
        alignment = _dot(exact[:, 12:15], normals[rows])
        cost = _match_cost(alignment, _dot(offsets, offsets), sigma2, kappa)
        first = _first_minimum_per_run(rows, cost)
        better = first[cost[first] < best[rows[first]]]
        closest[rows[better]] = points[rows[better]] + offsets[better]
        triangle_ids[rows[better]] = candidates[better]
        return closest, triangle_ids

    def _near_triangles(self, triangle_ids: np.ndarray, neighbours: int) -> np.ndarray:
        """``(N, neighbours)`` triangles with centroids nearest to each one's (itself first)."""
        if neighbours not in self._near:
            self._near[neighbours] = np.full((len(self.triangles), neighbours), -1, dtype=np.int64)
        table = self._near[neighbours]
        missing = np.unique(triangle_ids[table[triangle_ids, 0] < 0])
        if len(missing):
            _, near = self._centroid_tree.query(
                self._centroids[missing], neighbours, workers=self.threads
            )
            table[missing] = near.reshape(len(missing), neighbours)
        return table[triangle_ids]

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Unsigned distance ``(N,)`` of ``points: (N, 3)`` to the surface."""
        closest, _ = self.closest(points)
        return np.linalg.norm(closest - points, axis=1)


def _horn_matrix(m: np.ndarray) -> np.ndarray:
    """Symmetric 4x4 ``N`` with ``q^T N q = trace(R(q)^T m)`` for unit quaternions (w, x, y, z)."""
    (xx, xy, xz), (yx, yy, yz), (zx, zy, zz) = m
    return np.array(
        [
            [xx + yy + zz, zy - yz, xz - zx, yx - xy],
            [zy - yz, xx - yy - zz, xy + yx, xz + zx],
            [xz - zx, xy + yx, yy - xx - zz, yz + zy],
            [yx - xy, xz + zx, yz + zy, zz - xx - yy],
        ]
    )


def _best_unit_vector_on_cap(n: np.ndarray, cos_half: float) -> np.ndarray:
    """Maximise ``q^T n q`` over unit quaternions with ``q_w = cos_half`` exactly.

    With ``q = (c, s u)``, ``||u|| = 1``: maximise ``2 c s b.u + s^2 u^T A u``, a trust-region
    subproblem on the sphere solved through its secular equation in the eigenbasis of ``A``.
    """
    sin_half = np.sqrt(max(0.0, 1.0 - cos_half**2))
    if sin_half < 1e-9:
        return np.array([1.0, 0.0, 0.0, 0.0])
    b, a = n[1:, 0], n[1:, 1:]
    alphas, vectors = np.linalg.eigh(sin_half**2 * a)
    betas = cos_half * sin_half * (vectors.T @ b)
    top = alphas[-1]
    tiny = 1e-12 * max(1.0, np.abs(alphas).max(), np.abs(betas).max())
    gaps = top - alphas[:-1]
    if abs(betas[-1]) <= tiny and np.all(gaps > tiny):
        partial = betas[:-1] / gaps
        if partial @ partial <= 1.0:
            coefficients = np.append(partial, np.sqrt(1.0 - partial @ partial))
            return np.concatenate([[cos_half], sin_half * (vectors @ coefficients)])
    low = top + max(abs(betas[-1]), tiny)
    high = top + max(np.linalg.norm(betas), tiny)
    middle = 0.5 * (low + high)
    while low < middle < high:  # bisection down to adjacent floats
        norm2 = np.sum((betas / (middle - alphas)) ** 2)
        low, high = (middle, high) if norm2 > 1.0 else (low, middle)
        middle = 0.5 * (low + high)
    u = vectors @ (betas / (0.5 * (low + high) - alphas))
    return np.concatenate([[cos_half], sin_half * u / np.linalg.norm(u)])


def best_rotation_in_cap(h: np.ndarray, rotation0: np.ndarray, theta_max_deg: float) -> np.ndarray:
    """Rotation ``R`` maximising ``trace(R^T h)`` with angle of ``R R0^T`` at most ``theta_max``.

    ``h: (3, 3)``, ``rotation0: (3, 3)``. Writing ``R = Q R0`` the objective is
    ``trace(Q^T h R0^T) = q^T N q`` (Horn's quaternion form); its maximum over the spherical cap
    ``q_w >= cos(theta_max / 2)`` is the top eigenvector when that lies inside, and otherwise
    lies on the cap's boundary (a quadratic form on the sphere has no other local maximum).
    """
    n = _horn_matrix(h @ rotation0.T)
    _, vectors = np.linalg.eigh(n)
    q = vectors[:, -1] * (1.0 if vectors[0, -1] >= 0 else -1.0)
    cos_half = float(np.cos(np.radians(theta_max_deg) / 2.0))
    if q[0] < cos_half:
        q = _best_unit_vector_on_cap(n, cos_half)
    return matrix_from_quaternion(q) @ rotation0


def _project_to_ball(point: np.ndarray, centre: np.ndarray, radius: float) -> np.ndarray:
    offset = point - centre
    length = np.linalg.norm(offset)
    return point if length <= radius else centre + offset * (radius / length)


@dataclass
class _State:
    """Similarity as scale, rotation and the place of the source centroid."""

    scale: float
    rotation: np.ndarray
    centroid: np.ndarray


def _m_step(
    state: _State,
    initial: _State,
    centred: np.ndarray,
    normals: np.ndarray,
    matches: np.ndarray,
    match_normals: np.ndarray,
    sigma2: float,
    kappa: float,
    options: ImlopOptions,
) -> _State:
    """Minimise ``sum ||y - (s R x + t)||^2 / (2 sigma2) - kappa sum m . R n`` inside the bounds.

    ``centred: (N, 3)`` source points minus the source centroid, ``normals: (N, 3)``,
    ``matches, match_normals: (N, 3)`` (inliers only). Block coordinate descent over the
    centroid (projected onto the ball), the rotation (best on the cap) and the scale (clamped);
    each block is solved exactly inside its bound, so the objective never increases.
    """
    scale, rotation, centroid = state.scale, state.rotation, state.centroid
    low, high = initial.scale * (1 - options.scale_bound), initial.scale * (1 + options.scale_bound)
    mean_centred = centred.mean(axis=0)
    spread = np.sum(centred**2)
    for _ in range(options.m_step_rounds):
        free = matches.mean(axis=0) - scale * rotation @ mean_centred
        centroid = _project_to_ball(free, initial.centroid, options.translation_bound_mm)
        offsets = matches - centroid
        h = (scale / sigma2) * offsets.T @ centred + kappa * match_normals.T @ normals
        rotation = best_rotation_in_cap(h, initial.rotation, options.theta_max_deg)
        scale = float(np.clip(np.sum(offsets * (centred @ rotation.T)) / spread, low, high))
    return _State(scale, rotation, centroid)


def _kappa(angles: np.ndarray, max_kappa: float) -> float:
    """Robust vMF concentration from match angles ``(N,)`` in radians.

    For large ``kappa`` the angle is Rayleigh distributed with variance parameter ``1 / kappa``,
    so ``kappa = 2 ln 2 / median(angle)^2`` (robust against wrong-normal outliers, like the
    median estimate of ``sigma2``).
    """
    median = float(np.median(angles)) if len(angles) else np.pi
    return float(min(max_kappa, 2.0 * np.log(2.0) / max(median, 1e-12) ** 2))


def _angle_limit(kappa: float, sd_count: float) -> float:
    """``sd_count`` circular standard deviations ``sqrt(-2 ln R)`` in radians, at most pi.

    ``R = coth(kappa) - 1 / kappa`` is the mean resultant length of a 3-D vMF distribution.
    """
    if kappa <= 1e-6:
        return np.pi
    mean_resultant = 1.0 / np.tanh(kappa) - 1.0 / kappa
    return float(min(np.pi, sd_count * np.sqrt(-2.0 * np.log(mean_resultant))))


def _parameters(state: _State, start: _State, length: float) -> np.ndarray:
    """``(7,)`` offset from ``start`` in mm: rotation vector and log-scale times ``length``,
    centroid shift."""
    rotation = Rotation.from_matrix(state.rotation @ start.rotation.T).as_rotvec()
    log_scale = np.log(state.scale / start.scale)
    return np.concatenate(
        [rotation * length, [log_scale * length], state.centroid - start.centroid]
    )


def _bounded_state(
    parameters: np.ndarray, start: _State, length: float, options: ImlopOptions
) -> _State:
    """Inverse of :func:`_parameters`, projected onto the bounds (geodesically for rotation)."""
    rotation = parameters[:3] / length
    angle, limit = np.linalg.norm(rotation), np.radians(options.theta_max_deg)
    rotation *= min(1.0, limit / angle) if angle > 0 else 1.0
    bound = np.log1p(options.scale_bound), np.log1p(-options.scale_bound)
    log_scale = np.clip(parameters[3] / length, bound[1], bound[0])
    centroid = _project_to_ball(
        start.centroid + parameters[4:], start.centroid, options.translation_bound_mm
    )
    return _State(
        start.scale * float(np.exp(log_scale)),
        Rotation.from_rotvec(rotation).as_matrix() @ start.rotation,
        centroid,
    )


def _accelerated(
    state: _State, steps: list[np.ndarray], start: _State, length: float, options: ImlopOptions
) -> _State | None:
    """Extrapolated state when the last two updates ``steps`` agree in direction and shrink."""
    if len(steps) < 2 or options.max_extrapolation <= 0:
        return None
    last, before = steps[-1], steps[-2]
    norms = np.linalg.norm(last), np.linalg.norm(before)
    if min(norms) == 0 or last @ before < 0.95 * norms[0] * norms[1] or norms[0] >= norms[1]:
        return None
    ratio = norms[0] / norms[1]
    factor = min(ratio / (1 - ratio), options.max_extrapolation)
    parameters = _parameters(state, start, length) + factor * last
    return _bounded_state(parameters, start, length, options)


def register(
    points: np.ndarray,
    normals: np.ndarray,
    surface: Surface,
    initial: Similarity,
    options: ImlopOptions | None = None,
) -> ImlopResult:
    """Register an oriented cloud to ``surface`` with bounded-similarity IMLOP.

    ``points: (N, 3)`` and unit ``normals: (N, 3)`` in the source frame (normals toward the
    camera); ``initial`` maps the source frame to the surface. Each iteration finds the most
    likely oriented match of every transformed point (:meth:`Surface.oriented_match`; the
    closest point while ``kappa = 0``, in the first iteration), updates ``sigma2`` (median of
    ``d^2`` / 2.366) and ``kappa`` (robust, from the median normal angle), rejects outliers
    (chi-square on position, circular SD on orientation), solves the bounded M step over the
    inliers and, when successive updates agree, extrapolates them (Besl-McKay). It stops when no
    point moved more than ``displacement_tol`` times sigma in ``converged_iterations`` successive
    iterations: a move that small against the match noise no longer changes the estimate, while
    matches that flip between triangles can keep the pose jittering at that scale for ever.
    """
    options = options or ImlopOptions()
    points = np.asarray(points, dtype=np.float64)
    normals = np.asarray(normals, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or normals.shape != points.shape:
        raise ValueError(
            f"register needs points and normals (N, 3), got {points.shape}, {normals.shape}"
        )
    if len(points) < 3:
        raise ValueError(f"register needs at least 3 points, got {len(points)}")
    mean = points.mean(axis=0)
    centred = points - mean
    radius = float(np.sqrt(np.mean(np.sum(centred**2, axis=1))))
    start = _State(initial.scale, initial.rotation, initial.apply(mean[None])[0])
    state = start
    kappa, sigma2, inliers = 0.0, np.inf, np.ones(len(points), dtype=bool)
    still, converged, iteration = 0, False, 0
    steps: list[np.ndarray] = []
    for iteration in range(1, options.max_iterations + 1):
        transformed = state.scale * centred @ state.rotation.T + state.centroid
        matches, triangle_ids = surface.oriented_match(
            transformed, normals @ state.rotation.T, sigma2, kappa, options.match_neighbours
        )
        match_normals = surface.face_normals[triangle_ids]
        d2 = np.sum((matches - transformed) ** 2, axis=1)
        sigma2 = max(float(np.median(d2)) / CHI2_3DOF_MEDIAN, options.min_sigma_mm**2)
        cosines = np.sum(match_normals * (normals @ state.rotation.T), axis=1)
        inliers = d2 <= options.outlier_chi2 * sigma2
        if iteration > 1:
            angles = np.arccos(np.clip(cosines, -1.0, 1.0))
            kappa = _kappa(angles[inliers], options.max_kappa)
            inliers &= angles <= _angle_limit(kappa, options.outlier_angle_sd)
        if inliers.sum() < 3:
            break
        previous = state
        state = _m_step(
            state,
            start,
            centred[inliers],
            normals[inliers],
            matches[inliers],
            match_normals[inliers],
            sigma2,
            kappa,
            options,
        )
        moved = state.scale * centred @ state.rotation.T + state.centroid - transformed
        small = np.max(np.sum(moved**2, axis=1)) < options.displacement_tol**2 * sigma2
        still = still + 1 if small else 0
        if still >= options.converged_iterations:
            converged = True
            break
        length = radius * start.scale
        steps.append(_parameters(state, start, length) - _parameters(previous, start, length))
        jump = None if small else _accelerated(state, steps, start, length, options)
        if jump is not None:
            state, steps = jump, []
    translation = state.centroid - state.scale * state.rotation @ mean
    similarity = Similarity(state.scale, state.rotation, translation)
    rotation_offset = rotation_angle_deg(state.rotation @ start.rotation.T)
    scale_ratio = state.scale / start.scale
    return ImlopResult(
        similarity=similarity,
        iterations=iteration,
        converged=converged,
        rotation_bound_active=rotation_offset >= options.theta_max_deg * (1 - 1e-6),
        scale_bound_active=abs(scale_ratio - 1.0) >= options.scale_bound * (1 - 1e-9),
        translation_bound_active=bool(
            np.linalg.norm(state.centroid - start.centroid)
            >= options.translation_bound_mm * (1 - 1e-9)
        ),
        sigma2=sigma2,
        kappa=kappa,
        inliers=inliers,
    )
