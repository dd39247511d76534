"""Benchmark of the bounded IMLOP registration (docs/evaluation.md).

Times one registration of 3000 points against a 327,680-triangle cavity on one core, and
compares IMLOP with Open3D ICP with scaling (point to point) on clean data, with 2 % smooth depth
distortion and with 20 % gross outliers, from 10 degree / 3 mm / 10 % scale perturbations.

    OMP_NUM_THREADS=1 python bench/experiments/imlop.py
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import statistics  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import open3d as o3d  # noqa: E402
import torch  # noqa: E402

from endodepth.evaluation.ct import oriented_cloud, sample_uniform  # noqa: E402
from endodepth.evaluation.imlop import ImlopOptions, Similarity, Surface, register  # noqa: E402
from endodepth.geometry import invert, rotation_angle_deg  # noqa: E402
from endodepth.synthetic.cavity_scene import (  # noqa: E402
    K,
    camera_from_world,
    cavity_mesh,
    random_similarity_offset,
    render_depth,
)

RUNS = 7
TRIALS = 5


def perturbed(truth: Similarity, points: np.ndarray, seed: int) -> Similarity:
    """``truth`` then 10 degrees, 3 mm and +-10 % scale about the registered centroid."""
    rotation, shift, scale = random_similarity_offset(
        np.random.default_rng(seed), 10.0, 3.0, 0.1 if seed % 2 == 0 else -0.1
    )
    centre = truth.apply(points).mean(axis=0)
    translation = scale * rotation @ (truth.translation - centre) + centre + shift
    return Similarity(scale * truth.scale, rotation @ truth.rotation, translation)


def corrupted(points, normals, pixels, case: str, seed: int):
    """The cloud of one case and the indices of its uncorrupted points."""
    rng = np.random.default_rng(seed)
    points, normals = points.copy(), normals.copy()
    if case == "2 % smooth depth":
        u, v = pixels[:, 0] / 160.0, pixels[:, 1] / 128.0
        points *= (1 + 0.02 * np.sin(2 * np.pi * (u + 0.5 * v) + rng.uniform(0, 6)))[:, None]
    if case == "20 % outliers":
        bad = rng.choice(len(points), len(points) // 5, replace=False)
        points[bad] *= 1 + rng.uniform(0.10, 0.25, (len(bad), 1))
        random = rng.normal(size=(len(bad), 3))
        normals[bad] = random / np.linalg.norm(random, axis=1, keepdims=True)
        return points, normals, np.setdiff1d(np.arange(len(points)), bad)
    return points, normals, np.arange(len(points))


def open3d_icp(points, target, initial: Similarity, distance: float) -> Similarity:
    result = o3d.pipelines.registration.registration_icp(
        o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points)),
        target,
        distance,
        initial.matrix(),
        o3d.pipelines.registration.TransformationEstimationPointToPoint(with_scaling=True),
        o3d.pipelines.registration.ICPConvergenceCriteria(1e-9, 1e-9, 200),
    )
    return Similarity.from_matrix(result.transformation)


def main() -> None:
    torch.set_num_threads(1)
    mesh = cavity_mesh(7)
    cam_from_world = camera_from_world()
    world_from_cam = invert(cam_from_world)
    truth = Similarity(1.0, world_from_cam[:3, :3], world_from_cam[:3, 3])
    points, normals, pixels = oriented_cloud(render_depth(mesh, cam_from_world), K)
    chosen = sample_uniform(len(points), 3000, seed=0)
    points, normals, pixels = points[chosen], normals[chosen], pixels[chosen]
    start = time.perf_counter()
    surface = Surface(mesh.vertices, mesh.faces, threads=1)
    print(
        f"mesh: {len(mesh.faces)} triangles, surface built in {time.perf_counter() - start:.2f} s"
    )

    options = ImlopOptions()
    times, cpu_times, iterations = [], [], []
    for run in range(RUNS):
        initial = perturbed(truth, points, run)
        start, cpu_start = time.perf_counter(), time.process_time()
        result = register(points, normals, surface, initial, options)
        times.append(time.perf_counter() - start)
        cpu_times.append(time.process_time() - cpu_start)
        iterations.append(result.iterations)
    print(
        f"one registration, 3000 points, 1 thread: median {statistics.median(times):.3f} s wall "
        f"(min {min(times):.3f}, max {max(times):.3f}), median {statistics.median(cpu_times):.3f} s "
        f"CPU, {RUNS} runs, median {statistics.median(iterations)} iterations"
    )

    target = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(mesh.vertices))
    print(f"\nmean over {TRIALS} perturbations; TRE over the uncorrupted points, residual over all")
    print(
        f"{'case':18s} {'method':22s} {'rot deg':>8s} {'scale %':>8s} {'TRE mm':>8s} {'resid mm':>9s}"
    )
    for case in ("clean", "2 % smooth depth", "20 % outliers"):
        rows: dict[str, list[tuple[float, float, float, float]]] = {}
        for trial in range(TRIALS):
            cloud, cloud_normals, clean = corrupted(points, normals, pixels, case, 100 + trial)
            initial = perturbed(truth, cloud, trial)
            estimates = {
                "IMLOP (bounded)": register(
                    cloud, cloud_normals, surface, initial, options
                ).similarity
            }
            for distance in (1.0, 3.0, 10.0):
                estimates[f"Open3D ICP+scale d={distance:g}"] = open3d_icp(
                    cloud, target, initial, distance
                )
            for name, estimate in estimates.items():
                registered = estimate.apply(cloud)
                rows.setdefault(name, []).append(
                    (
                        rotation_angle_deg(estimate.rotation @ truth.rotation.T),
                        100 * abs(estimate.scale - 1),
                        float(
                            np.linalg.norm(
                                registered[clean] - truth.apply(cloud[clean]), axis=1
                            ).mean()
                        ),
                        float(surface.distance(registered).mean()),
                    )
                )
        for name, values in rows.items():
            angle, scale, tre, residual = np.mean(values, axis=0)
            print(f"{case:18s} {name:22s} {angle:8.3f} {scale:8.3f} {tre:8.4f} {residual:9.4f}")


if __name__ == "__main__":
    main()
