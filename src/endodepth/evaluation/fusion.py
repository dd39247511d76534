"""Fusion of per-frame depth into one 3D model of a video, scored against CT (issue 14).

The paper's future work: "fuse depth maps from single frames to form an entire 3D model". One
video: predicted depths (up to scale) -> SfM units (the Depth Scaling of eq. 6 per frame, or one
robust global scale) -> a TSDF volume integrated with the SfM poses (Open3D
``ScalableTSDFVolume``) -> a coloured triangle mesh. The SfM sparse cloud alone, meshed by ball
pivoting, is the reference that needs no network. Each model is registered to the CT surface
(landmark alignment through the SfM poses, then the bounded similarity IMLOP) and scored:
accuracy (model vertices to CT, mm), completeness (share of the viewed CT surface within
``completeness_mm`` of the model) and, on synthetic data, the true error at the true pose.
Formats, rules and measurements: docs/evaluation.md, section 7.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import open3d as o3d
import pandas as pd
from scipy.spatial import cKDTree

from endodepth.atomic import atomic_path
from endodepth.evaluation.imlop import ImlopOptions, ImlopResult, Similarity, Surface, register
from endodepth.geometry import backproject, invert, umeyama
from endodepth.grid import GridMapping
from endodepth.options import StageOptions
from endodepth.synthetic.render import cast, make_scene
from endodepth.training_data.sparse_video import SparseVideo

__all__ = [
    "SCALINGS",
    "TABLE_COLUMNS",
    "CtRegistration",
    "FusionGrid",
    "FusionOptions",
    "FusionOutcome",
    "Landmarks",
    "camera_centres",
    "cameras_in_ct",
    "completeness",
    "fuse",
    "fused_models",
    "fused_models_wide",
    "fusion_evaluation",
    "fusion_grid",
    "in_vertex_order",
    "global_scale",
    "invert_similarity",
    "landmark_alignment",
    "mesh_arrays",
    "orient_toward_cameras",
    "plot_fusion",
    "read_fold_fusions",
    "register_model",
    "score_model",
    "sfm_reference_mesh",
    "true_alignment",
    "video_landmarks",
    "viewed_points",
    "write_mesh",
]

log = logging.getLogger(__name__)

SCALINGS = ("global", "depth_scaling")
BLOCK_COUNT = 50000
"""Initial capacity of the voxel-block hash map (it grows when needed)."""


@dataclass(frozen=True)
class FusionOptions(StageOptions):
    """Fusion and its scoring (config section ``evaluation.fusion``, see the schema).

    The volume is sized from the video's own depth range, in scene units (SfM units): with
    ``d`` the median depth of the video's sparse SfM points, the voxel is ``d /
    voxel_divisor``, the truncation ``truncation_voxels`` voxels and depths beyond
    ``max_depth_ratio * d`` are not integrated (the same range, in mm, bounds the viewed CT
    region).
    """

    section: ClassVar[str] = "evaluation.fusion"

    scaling: str = "global"
    """Scaling of the model written as ``fused.ply``: ``global`` or ``depth_scaling``."""
    voxel_divisor: float = 32.0
    truncation_voxels: float = 4.0
    max_depth_ratio: float = 2.0
    min_weight: float = 3.0
    """A voxel is part of the surface when at least this many frames saw it (TSDF weight)."""
    min_frames: int = 10
    """Fewest SfM-registered frames a video needs for fusion."""
    completeness_mm: float = 1.0
    n_points: int = 5000
    """Model vertices registered by IMLOP (drawn uniformly, seed ``seed``)."""
    viewed_spacing_mm: float = 0.25
    """Spacing of the viewed CT points (voxel down-sampling of the ray hits)."""
    seed: int = 0


@dataclass(frozen=True)
class FusionGrid:
    """TSDF sizes in scene units: ``voxel``, ``truncation`` and the largest fused ``max_depth``."""

    voxel: float
    truncation: float
    max_depth: float


def fusion_grid(median_depth: float, options: FusionOptions) -> FusionGrid:
    """The documented rule: voxel ``d / voxel_divisor``, truncation ``truncation_voxels``
    voxels, range ``max_depth_ratio * d``, for the median scene depth ``d``."""
    voxel = median_depth / options.voxel_divisor
    return FusionGrid(
        voxel, options.truncation_voxels * voxel, options.max_depth_ratio * median_depth
    )


def global_scale(depth: np.ndarray, sparse: list[np.ndarray]) -> float:
    """One robust scale for a whole video: the median of ``Z^s / Z'`` over every sparse point of
    every frame (``depth: (N, H, W)`` predictions, ``sparse``: N sparse depth maps, 0 = none)."""
    ratios = [s[s > 0] / np.maximum(d[s > 0], 1e-6) for d, s in zip(depth, sparse, strict=True)]
    pooled = np.concatenate(ratios)
    if len(pooled) == 0:
        raise ValueError("no sparse SfM point in any frame: no scale for the predictions")
    return float(np.median(pooled))


def fuse(
    name: str,
    depth: np.ndarray,
    images: np.ndarray,
    mask: np.ndarray,
    K: np.ndarray,
    cam_from_world: np.ndarray,
    grid: FusionGrid,
    min_weight: float,
) -> o3d.geometry.TriangleMesh:
    """TSDF fusion of ``depth: (N, H, W)`` z-depth in scene units, ``images: (N, H, W, 3)``
    uint8 RGB, ``mask: (H, W)`` bool, ``K: (3, 3)``, poses ``cam_from_world: (N, 4, 4)``.
    Returns the marching-cubes mesh of the voxels integrated with weight ``min_weight`` or
    more (frames), with vertex colours, in the world frame.

    The volume is Open3D's hashed voxel-block TSDF (``o3d.t.geometry.VoxelBlockGrid``, blocks
    of 8^3 voxels allocated where the frames' depths fall), the tensor successor of the
    legacy ``ScalableTSDFVolume``; the legacy class allocates its blocks from the depth
    divided by 1000 (Open3D 0.20), so at scene depths of a few units only blocks around the
    camera exist (docs/evaluation.md, section 7). ``ValueError`` naming video ``name`` when
    the volume stays empty.
    """
    height, width = mask.shape
    volume = o3d.t.geometry.VoxelBlockGrid(
        attr_names=("tsdf", "weight", "color"),
        attr_dtypes=(o3d.core.float32, o3d.core.float32, o3d.core.float32),
        attr_channels=((1), (1), (3)),
        voxel_size=grid.voxel,
        block_resolution=8,
        block_count=BLOCK_COUNT,
    )
    intrinsic = o3d.core.Tensor(K, dtype=o3d.core.float64)
    truncation = grid.truncation / grid.voxel
    integrated = 0
    for j in range(len(depth)):
        usable = mask & np.isfinite(depth[j]) & (depth[j] > 0) & (depth[j] <= grid.max_depth)
        if not usable.any():
            continue
        frame_depth = np.where(usable, depth[j], 0.0).astype(np.float32)
        depth_image = o3d.t.geometry.Image(o3d.core.Tensor(frame_depth))
        colour = o3d.t.geometry.Image(o3d.core.Tensor(images[j].astype(np.float32) / 255.0))
        extrinsic = o3d.core.Tensor(cam_from_world[j], dtype=o3d.core.float64)
        blocks = volume.compute_unique_block_coordinates(
            depth_image, intrinsic, extrinsic, 1.0, grid.max_depth, truncation
        )
        volume.integrate(
            blocks,
            depth_image,
            colour,
            intrinsic,
            intrinsic,
            extrinsic,
            1.0,
            grid.max_depth,
            truncation,
        )
        integrated += 1
    mesh = o3d.geometry.TriangleMesh()
    if integrated:
        mesh = in_vertex_order(volume.extract_triangle_mesh(weight_threshold=min_weight))
    if len(mesh.triangles) == 0:
        raise ValueError(
            f"video {name}: the TSDF volume of {len(depth)} frames is empty (no surface seen by "
            f"{min_weight:g} frames within the range {grid.max_depth:.3g} scene units); check "
            "the predictions and evaluation.fusion.max_depth_ratio"
        )
    return mesh


def in_vertex_order(mesh: o3d.t.geometry.TriangleMesh) -> o3d.geometry.TriangleMesh:
    """The legacy mesh of ``mesh`` with its vertices sorted by (x, y, z) and its triangles by
    their vertex ids. The voxel-block grid's parallel hashing returns the same mesh in a
    varying order from run to run; sorted, the vertex sampling of the registration, and with
    it every score, is the same in every run."""
    legacy = mesh.to_legacy()
    vertices = np.asarray(legacy.vertices)
    order = np.lexsort(vertices.T[::-1])
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    triangles = rank[np.asarray(legacy.triangles)]
    triangles = triangles[np.lexsort(triangles.T[::-1])]
    ordered = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(vertices[order]), o3d.utility.Vector3iVector(triangles)
    )
    if legacy.has_vertex_colors():
        ordered.vertex_colors = o3d.utility.Vector3dVector(np.asarray(legacy.vertex_colors)[order])
    return ordered


def orient_toward_cameras(mesh: o3d.geometry.TriangleMesh, centres: np.ndarray) -> None:
    """Give ``mesh`` vertex normals facing the cameras (the cavity side, as IMLOP expects),
    reversing the winding when most vertices face away from their nearest camera centre
    ``centres: (C, 3)``."""
    mesh.compute_vertex_normals()
    vertices, normals = np.asarray(mesh.vertices), np.asarray(mesh.vertex_normals)
    nearest = _nearest(centres, vertices)
    if np.mean(np.sum((centres[nearest] - vertices) * normals, axis=1) > 0) < 0.5:
        mesh.triangles = o3d.utility.Vector3iVector(np.asarray(mesh.triangles)[:, ::-1])
        mesh.compute_vertex_normals()


def _nearest(centres: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Index ``(P,)`` of the nearest of ``centres: (C, 3)`` to each of ``points: (P, 3)``."""
    return cKDTree(centres).query(points)[1]


def sfm_reference_mesh(points: np.ndarray, centres: np.ndarray) -> o3d.geometry.TriangleMesh:
    """Ball-pivoting mesh of the SfM sparse cloud ``points: (P, 3)`` (the reference without a
    network). Normals from 16 neighbours, turned toward the nearest camera centre; ball radii
    1, 2 and 4 times the median nearest-neighbour spacing."""
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    cloud.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(16))
    normals = np.asarray(cloud.normals)
    towards = centres[_nearest(centres, points)] - points
    normals *= np.where(np.sum(normals * towards, axis=1, keepdims=True) < 0, -1.0, 1.0)
    cloud.normals = o3d.utility.Vector3dVector(normals)
    spacing = float(np.median(cloud.compute_nearest_neighbor_distance()))
    radii = o3d.utility.DoubleVector([spacing, 2 * spacing, 4 * spacing])
    mesh = o3d.geometry.TriangleMesh.create_from_point_cloud_ball_pivoting(cloud, radii)
    orient_toward_cameras(mesh, centres)
    return mesh


def mesh_arrays(mesh: o3d.geometry.TriangleMesh) -> tuple[np.ndarray, np.ndarray]:
    """``vertices (V, 3)`` float64 and ``triangles (T, 3)`` int64 of an Open3D mesh."""
    return np.asarray(mesh.vertices).copy(), np.asarray(mesh.triangles).astype(np.int64)


def landmark_alignment(
    mesh: o3d.geometry.TriangleMesh,
    K: np.ndarray,
    cam_from_world: np.ndarray,
    pixels: np.ndarray,
    ct_points: np.ndarray,
) -> tuple[Similarity, int]:
    """Similarity world -> CT from landmarks of several frames, through the SfM poses.

    Landmark ``l`` was picked at network-grid pixel ``pixels[l]`` of the frame with pose
    ``cam_from_world[l]: (4, 4)`` (``(L, 4, 4)`` in all); its ray is cast onto ``mesh`` and the
    hit is paired with ``ct_points[l]`` (mm). Umeyama's similarity of the pairs; returns it
    and the number of landmarks whose ray hit the model (``ValueError`` when under 3).
    """
    rays = np.concatenate([pixels, np.ones((len(pixels), 1))], axis=1) @ np.linalg.inv(K).T
    world_from_cam = np.stack([invert(pose) for pose in cam_from_world])
    directions = np.einsum("lij,lj->li", world_from_cam[:, :3, :3], rays)
    origins = world_from_cam[:, :3, 3]
    vertices, triangles = mesh_arrays(mesh)
    t_hit = cast(make_scene(vertices, triangles), origins, directions)["t_hit"]
    hit = np.isfinite(t_hit)
    if hit.sum() < 3:
        raise ValueError(
            f"only {int(hit.sum())} of {len(pixels)} landmark rays hit the model; "
            "the landmark alignment needs 3"
        )
    model_points = origins[hit] + t_hit[hit, None] * directions[hit]
    scale, rotation, translation = umeyama(model_points, ct_points[hit])
    return Similarity(scale, rotation, translation), int(hit.sum())


@dataclass(frozen=True)
class Landmarks:
    """Landmark pairs of a video on the network grid: ``K (3, 3)``, the pose of each
    landmark's frame ``cam_from_world (L, 4, 4)``, ``pixels (L, 2)``, ``ct_points (L, 3)`` mm."""

    K: np.ndarray
    cam_from_world: np.ndarray
    pixels: np.ndarray
    ct_points: np.ndarray


@dataclass(frozen=True)
class CtRegistration:
    """A model registered to CT: the landmark alignment, the IMLOP result, landmarks hit."""

    initial: Similarity
    imlop: ImlopResult
    landmarks_hit: int

    @property
    def ct_from_world(self) -> Similarity:
        return self.imlop.similarity


def register_model(
    mesh: o3d.geometry.TriangleMesh,
    surface: Surface,
    landmarks: Landmarks,
    options: FusionOptions,
    imlop: ImlopOptions,
) -> CtRegistration:
    """Landmark alignment, then bounded IMLOP of ``options.n_points`` model vertices (with
    their normals, facing the cameras) to the CT ``surface``."""
    initial, hits = landmark_alignment(
        mesh, landmarks.K, landmarks.cam_from_world, landmarks.pixels, landmarks.ct_points
    )
    vertices, normals = np.asarray(mesh.vertices), np.asarray(mesh.vertex_normals)
    rng = np.random.default_rng(options.seed)
    count = min(options.n_points, len(vertices))
    chosen = np.sort(rng.choice(len(vertices), size=count, replace=False))
    result = register(vertices[chosen], normals[chosen], surface, initial, imlop)
    return CtRegistration(initial, result, hits)


def cameras_in_ct(cam_from_world: np.ndarray, ct_from_world: Similarity) -> np.ndarray:
    """Rigid ``cam_from_ct (N, 4, 4)`` in mm of SfM cameras ``cam_from_world (N, 4, 4)`` once
    the world is mapped to CT by the similarity ``ct_from_world`` (camera points scale by s)."""
    cam_from_ct = cam_from_world @ invert_similarity(ct_from_world)
    cam_from_ct[:, :3, :] *= ct_from_world.scale
    return cam_from_ct


def invert_similarity(similarity: Similarity) -> np.ndarray:
    """4x4 matrix of the inverse of ``similarity``."""
    inverse = np.eye(4)
    inverse[:3, :3] = similarity.rotation.T / similarity.scale
    inverse[:3, 3] = -inverse[:3, :3] @ similarity.translation
    return inverse


def viewed_points(
    ct_scene: o3d.t.geometry.RaycastingScene,
    K: np.ndarray,
    mask: np.ndarray,
    cam_from_ct: np.ndarray,
    max_depth_mm: float,
    spacing_mm: float,
) -> np.ndarray:
    """The viewed region ``(M, 3)``: CT surface points that the cameras ``cam_from_ct: (N, 4,
    4)`` (mm) see through the pixels of ``mask: (H, W)`` with ``K``, at z-depth up to
    ``max_depth_mm``, down-sampled to one point per ``spacing_mm`` voxel."""
    rays = backproject(np.ones(mask.shape), K)[mask]  # z = 1: t_hit is z-depth
    hits = []
    for pose in cam_from_ct:
        world_from_cam = invert(pose)
        directions = rays @ world_from_cam[:3, :3].T
        origins = np.broadcast_to(world_from_cam[:3, 3], directions.shape)
        t_hit = cast(ct_scene, origins, directions)["t_hit"]
        seen = np.isfinite(t_hit) & (t_hit <= max_depth_mm)
        hits.append(origins[seen] + t_hit[seen, None] * directions[seen])
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.concatenate(hits)))
    return np.asarray(cloud.voxel_down_sample(spacing_mm).points)


def completeness(
    viewed: np.ndarray, vertices: np.ndarray, triangles: np.ndarray, threshold: float
) -> float:
    """Share of the ``viewed: (M, 3)`` points within ``threshold`` of the model mesh."""
    if len(viewed) == 0:
        raise ValueError("the viewed region is empty: no CT point is seen within the depth range")
    scene = make_scene(vertices, triangles)
    query = o3d.core.Tensor(np.ascontiguousarray(viewed, dtype=np.float32))
    distance = scene.compute_distance(query).numpy()
    return float(np.mean(distance <= threshold))


def true_alignment(sfm_cam_from_world: np.ndarray, true_cam_from_ct: np.ndarray) -> Similarity:
    """Synthetic data: the similarity SfM world -> CT that maps the SfM camera centres onto
    the true ones (Umeyama), both ``(N, 4, 4)`` for the same frames: the true pose of a model."""
    sfm_centres = np.stack([invert(pose)[:3, 3] for pose in sfm_cam_from_world])
    true_centres = np.stack([invert(pose)[:3, 3] for pose in true_cam_from_ct])
    scale, rotation, translation = umeyama(sfm_centres, true_centres)
    return Similarity(scale, rotation, translation)


def score_model(
    mesh: o3d.geometry.TriangleMesh,
    registration: CtRegistration,
    surface: Surface,
    viewed: np.ndarray,
    threshold_mm: float,
    truth: Similarity | None = None,
) -> tuple[dict[str, float], np.ndarray]:
    """Scores of a model registered to CT, and the ``(V,)`` distance of each registered vertex
    to the CT ``surface`` (mm).

    ``viewed: (M, 3)`` the viewed CT region (:func:`viewed_points`). Scores:
    ``accuracy_mean_mm``, ``accuracy_p95_mm``, ``completeness``, ``initial_accuracy_mean_mm``
    (after the landmark alignment), ``vertices``, ``landmarks_hit``, ``scale``,
    ``iterations``, ``bound_active`` and, with ``truth`` (the true SfM-to-CT similarity,
    :func:`true_alignment`), ``true_accuracy_mean_mm``, ``true_accuracy_p95_mm``,
    ``true_completeness`` (the model at its true pose) and ``tre_mm`` (mean distance between
    the registered and the true places of the vertices).
    """
    vertices, triangles = mesh_arrays(mesh)
    registered = registration.ct_from_world.apply(vertices)
    distance = surface.distance(registered)
    values = {
        "accuracy_mean_mm": float(distance.mean()),
        "accuracy_p95_mm": float(np.percentile(distance, 95)),
        "completeness": completeness(viewed, registered, triangles, threshold_mm),
        "initial_accuracy_mean_mm": float(
            surface.distance(registration.initial.apply(vertices)).mean()
        ),
        "vertices": float(len(vertices)),
        "landmarks_hit": float(registration.landmarks_hit),
        "scale": registration.ct_from_world.scale,
        "iterations": float(registration.imlop.iterations),
        "bound_active": float(registration.imlop.bound_active),
    }
    if truth is not None:
        true_place = truth.apply(vertices)
        true_distance = surface.distance(true_place)
        values |= {
            "true_accuracy_mean_mm": float(true_distance.mean()),
            "true_accuracy_p95_mm": float(np.percentile(true_distance, 95)),
            "true_completeness": completeness(viewed, true_place, triangles, threshold_mm),
            "tre_mm": float(np.linalg.norm(registered - true_place, axis=1).mean()),
        }
    return values, distance


def video_landmarks(table: pd.DataFrame, video: SparseVideo, mapping: GridMapping) -> Landmarks:
    """The landmarks of ``table`` (columns ``frame, landmark, u, v, x_mm, y_mm, z_mm``, raw
    pixels) in frames that SfM registered, on the network grid with their frames' SfM poses."""
    position = {int(frame): j for j, frame in enumerate(video.frame_index)}
    kept = table[table["frame"].astype(int).isin(position)]
    frames = [position[int(frame)] for frame in kept["frame"]]
    return Landmarks(
        K=video.K,
        cam_from_world=video.cam_from_world[frames],
        pixels=mapping.network_from_raw(kept[["u", "v"]].to_numpy(np.float64)),
        ct_points=kept[["x_mm", "y_mm", "z_mm"]].to_numpy(np.float64),
    )


@dataclass(frozen=True)
class FusionOutcome:
    """What :func:`fusion_evaluation` gives for one video."""

    models: dict[str, o3d.geometry.TriangleMesh]
    """``fused_global``, ``fused_depth_scaling`` and ``sfm_reference``, registered to CT (mm)."""
    distance_mm: dict[str, np.ndarray]
    """Per model, ``(V,)`` distance of each vertex to the CT surface."""
    table: pd.DataFrame
    """Columns ``video, model, metric, value`` (:data:`TABLE_COLUMNS`)."""


TABLE_COLUMNS = ["video", "model", "metric", "value"]


def read_fold_fusions(paths: list[os.PathLike]) -> pd.DataFrame:
    """The ``fusion.csv`` of folds (rule ``fusion``: ``fold`` then :data:`TABLE_COLUMNS`) as
    one long table."""
    return pd.concat([pd.read_csv(path) for path in paths], ignore_index=True)


def fused_models_wide(fusions: pd.DataFrame, metrics: list[str]) -> pd.DataFrame:
    """The models of :func:`read_fold_fusions` (not the ``video`` rows): index ``(fold,
    video, model)``, a column per metric of ``metrics`` that the table holds."""
    models = fusions[(fusions["model"] != "video") & fusions["metric"].isin(metrics)]
    return models.pivot_table(
        index=["fold", "video", "model"], columns="metric", values="value", aggfunc="first"
    )


def camera_centres(cam_from_world: np.ndarray) -> np.ndarray:
    """Camera centres ``(N, 3)`` of poses ``cam_from_world: (N, 4, 4)``."""
    return np.stack([invert(pose)[:3, 3] for pose in cam_from_world])


def fused_models(
    name: str,
    depth: np.ndarray,
    frame_scale: np.ndarray,
    video: SparseVideo,
    grid: FusionGrid,
    min_weight: float,
) -> tuple[dict[str, o3d.geometry.TriangleMesh], dict[str, float]]:
    """The two fused models (``depth: (N, H, W)`` predictions up to scale scaled by one
    global scale or by each frame's eq. 6 scale ``frame_scale: (N,)``) and the SfM-only
    reference, all in the SfM world with normals facing the cameras; and the scales used."""
    centres = camera_centres(video.cam_from_world)
    scale = global_scale(depth, [video.sparse_depth(j) for j in range(len(video))])
    scales = {"global": np.full(len(video), scale), "depth_scaling": frame_scale}
    models = {}
    for scaling in SCALINGS:
        scaled = np.maximum(depth, 0.0) * scales[scaling][:, None, None]
        mesh = fuse(
            name, scaled, video.images, video.mask, video.K, video.cam_from_world, grid, min_weight
        )
        orient_toward_cameras(mesh, centres)
        models[f"fused_{scaling}"] = mesh
    points = video.points[["x", "y", "z"]].to_numpy(np.float64)
    models["sfm_reference"] = sfm_reference_mesh(points, centres)
    drift = float(np.std(frame_scale) / np.mean(frame_scale))
    return models, {"global_scale": scale, "depth_scaling_scale_cv": drift}


def fusion_evaluation(
    name: str,
    depth: np.ndarray,
    frame_scale: np.ndarray,
    video: SparseVideo,
    mapping: GridMapping,
    surface: Surface,
    landmark_table: pd.DataFrame,
    options: FusionOptions,
    imlop: ImlopOptions,
    true_cam_from_ct: np.ndarray | None = None,
) -> FusionOutcome:
    """Fuse video ``name`` and score its models against the CT ``surface`` (section 7 of
    docs/evaluation.md). ``true_cam_from_ct: (N, 4, 4)`` the true poses (mm) of the registered
    frames on synthetic data: the viewed region is then what the true cameras see and the true
    errors are scored; otherwise the viewed region is what the registered SfM cameras see
    (registration of the ``options.scaling`` model)."""
    if len(video) < options.min_frames:
        raise ValueError(
            f"video {name}: SfM registered {len(video)} frames; fusion needs at least "
            f"{options.min_frames} (evaluation.fusion.min_frames)"
        )
    grid = fusion_grid(float(np.median(video.observations["depth"])), options)
    models, scales = fused_models(name, depth, frame_scale, video, grid, options.min_weight)
    landmarks = video_landmarks(landmark_table, video, mapping)
    registrations = {}
    for model, mesh in models.items():
        try:
            registrations[model] = register_model(mesh, surface, landmarks, options, imlop)
        except ValueError as error:
            raise ValueError(f"video {name}: {model}: {error}") from error
    truth = None
    if true_cam_from_ct is not None:
        truth = true_alignment(video.cam_from_world, true_cam_from_ct)
        cameras, mm_per_unit = true_cam_from_ct, truth.scale
    else:
        ct_from_world = registrations[f"fused_{options.scaling}"].ct_from_world
        cameras, mm_per_unit = (
            cameras_in_ct(video.cam_from_world, ct_from_world),
            ct_from_world.scale,
        )
    ct_scene = make_scene(surface.vertices, surface.triangles)
    viewed = viewed_points(
        ct_scene,
        video.K,
        video.mask,
        cameras,
        mm_per_unit * grid.max_depth,
        options.viewed_spacing_mm,
    )
    common = scales | {
        "voxel": grid.voxel,
        "truncation": grid.truncation,
        "max_depth": grid.max_depth,
        "viewed_points": float(len(viewed)),
        "frames": float(len(video)),
    }
    rows, distances = [(name, "video", metric, value) for metric, value in common.items()], {}
    for model, registration in registrations.items():
        values, distances[model] = score_model(
            models[model], registration, surface, viewed, options.completeness_mm, truth
        )
        rows += [(name, model, metric, value) for metric, value in values.items()]
        mesh = models[model]
        mesh.vertices = o3d.utility.Vector3dVector(
            registration.ct_from_world.apply(np.asarray(mesh.vertices))
        )
        mesh.compute_vertex_normals()
        log.info("video %s: %s %s", name, model, values)
    return FusionOutcome(models, distances, pd.DataFrame(rows, columns=TABLE_COLUMNS))


def write_mesh(path: str | os.PathLike, mesh: o3d.geometry.TriangleMesh) -> None:
    """Write a PLY mesh (with its vertex colours and normals) atomically."""
    with atomic_path(path) as temporary:
        if not o3d.io.write_triangle_mesh(str(temporary), mesh, write_ascii=False):
            raise OSError(f"could not write the mesh {path}")


def plot_fusion(
    path: str | os.PathLike,
    outcome: FusionOutcome,
    model: str,
    surface: Surface,
    max_distance_mm: float = 2.0,
    max_points: int = 20000,
) -> None:
    """The figure: ``model``'s vertices over the CT surface near it (grey), coloured by their
    distance to CT (0 to ``max_distance_mm``), from two viewpoints (PNG, atomic)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    vertices = np.asarray(outcome.models[model].vertices)
    distance = outcome.distance_mm[model]
    low, high = vertices.min(axis=0) - 2.0, vertices.max(axis=0) + 2.0
    near = surface.vertices[np.all((surface.vertices >= low) & (surface.vertices <= high), axis=1)]
    rng = np.random.default_rng(0)
    shown = rng.choice(len(vertices), size=min(max_points, len(vertices)), replace=False)
    ct_shown = rng.choice(len(near), size=min(max_points, len(near)), replace=False)
    figure = plt.figure(figsize=(11, 5))
    for panel, (elevation, azimuth) in enumerate([(20, -60), (20, 60)], start=1):
        axes = figure.add_subplot(1, 2, panel, projection="3d")
        axes.scatter(*near[ct_shown].T, s=0.3, c="0.75", alpha=0.3)
        points = axes.scatter(
            *vertices[shown].T,
            s=0.6,
            c=distance[shown],
            cmap="viridis",
            vmin=0,
            vmax=max_distance_mm,
        )
        axes.view_init(elev=elevation, azim=azimuth)
        axes.set_box_aspect(np.ptp(vertices, axis=0))  # equal scale on the three axes
        axes.set_xlabel("x mm")
        axes.set_ylabel("y mm")
        axes.set_zlabel("z mm")
        axes.set_title(f"{model} over CT (view {panel})")
    figure.colorbar(points, ax=figure.axes, shrink=0.6, label="distance to CT (mm)")
    with atomic_path(path) as temporary:
        figure.savefig(temporary, dpi=110)
    plt.close(figure)
