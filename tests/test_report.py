"""Report helpers: the CT scale of the shown frame, the CT crop, the first registered cloud."""

import numpy as np
import pandas as pd

from endodepth.evaluation.ct import read_first_registered_cloud
from endodepth.evaluation.report import ct_scale, summary_html, surface_near


def test_ct_scale_is_the_frames_ct_scale():
    per_frame = pd.DataFrame(
        {
            "evaluation": ["ct", "ct", "ct", "sfm"],
            "frame": [4, 4, 9, 9],
            "metric": ["residual_mm", "scale", "scale", "scale"],
            "value": [0.4, 7.5, 8.0, 1.0],
        }
    )
    assert ct_scale(per_frame, 4) == 7.5
    assert ct_scale(per_frame, 9) == 8.0


def test_surface_near_keeps_the_vertices_inside_the_grown_box_thinned():
    grid = np.stack(np.meshgrid(*[np.arange(-10.0, 10.5, 0.5)] * 3), -1).reshape(-1, 3)
    cloud = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
    near = surface_near(grid, cloud, margin_mm=2.0, max_points=10**6)
    inside = np.all((grid > -2.0) & (grid < 3.0), axis=1)
    np.testing.assert_array_equal(near, grid[inside])
    thinned = surface_near(grid, cloud, margin_mm=2.0, max_points=100)
    np.testing.assert_array_equal(thinned, grid[inside][:: len(grid[inside]) // 100])


def test_first_registered_cloud_or_none(tmp_path):
    registered = np.arange(24.0).reshape(2, 4, 3)
    np.savez(tmp_path / "clouds.npz", frame=np.array([12, 30]), registered=registered)
    frame, cloud = read_first_registered_cloud(tmp_path / "clouds.npz")
    assert frame == 12
    np.testing.assert_array_equal(cloud, registered[0])
    np.savez(tmp_path / "empty.npz", frame=np.zeros(0, np.int64), registered=np.zeros((0, 4, 3)))
    assert read_first_registered_cloud(tmp_path / "empty.npz") is None


def test_fusion_table_puts_the_per_frame_residual_beside_the_fused_scores(tmp_path):
    from endodepth.evaluation.report import FoldFiles, fusion_table

    summary = pd.DataFrame(
        {
            "fold": ["fold_p4", "fold_p4"],
            "method": ["m", "m"],
            "evaluation": ["ct", "sfm"],
            "scaling": ["similarity", "median"],
            "metric": ["residual_mm", "abs_rel"],
            "mean": [0.46, 0.1],
            "std": [0.03, 0.01],
            "median": [0.45, 0.1],
            "n": [20, 100],
        }
    )
    summary.to_csv(tmp_path / "eval.csv", index=False)
    rows = [("p4", "fused_global", "accuracy_mean_mm", 0.8), ("p4", "video", "voxel", 0.2)]
    rows += [("p4", "fused_global", "completeness", 0.85)]
    fusion = pd.DataFrame(rows, columns=["video", "model", "metric", "value"])
    fusion.insert(0, "fold", "fold_p4")
    fusion.to_csv(tmp_path / "fusion.csv", index=False)
    fold = FoldFiles("fold_p4", tmp_path / "eval.csv", tmp_path / "x", tmp_path / "y")
    lines = fusion_table([fold], [tmp_path / "fusion.csv"]).splitlines()
    assert lines[0] == (
        "| fold | video | model | accuracy mean mm | completeness | per-frame CT residual mm |"
    )
    assert lines[2] == "| fold_p4 | p4 | fused_global | 0.800 | 0.850 | 0.460 |"


def test_summary_html_has_one_table_per_evaluation_and_scaling():
    rows = [
        ("sfm", "depth_scaling", "abs_rel", 0.1234567, 0.02, 0.11, 40),
        ("sfm", "depth_scaling", "rmse", 1.5, 0.5, 1.4, 40),
        ("ct", "similarity", "residual_mm", 0.75, 0.1, 0.7, 3),
    ]
    columns = ["evaluation", "scaling", "metric", "mean", "std", "median", "n"]
    summary = pd.DataFrame(rows, columns=columns)
    summary.insert(0, "method", "sfl+dcl")
    summary.insert(0, "fold", "fold_p<3>")
    page = summary_html(summary)
    assert page.startswith("<!DOCTYPE html>") and page.count("<table") == 2
    assert "Evaluation of fold_p&lt;3&gt; (sfl+dcl)" in page
    sfm, ct = page.index("sfm, scaling: depth_scaling"), page.index("ct, scaling: similarity")
    assert sfm < page.index("<td>abs_rel</td>") < page.index("<td>rmse</td>") < ct
    assert "<td>0.1235</td>" in page and "<td>40</td>" in page
