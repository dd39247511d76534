"""A contact sheet PNG per subject so that a person can see what was made: raw frames, the same
frames undistorted, their depth, and calibration and landmark frames."""

from __future__ import annotations

import cv2
import numpy as np
import pandas as pd

from endodepth.camera import Camera, undistortion_maps

__all__ = ["contact_sheet", "depth_colour"]

_FONT = cv2.FONT_HERSHEY_SIMPLEX


def depth_colour(depth: np.ndarray, max_depth_mm: float) -> np.ndarray:
    """RGB ``(H, W, 3)`` uint8 picture of ``depth: (H, W)`` (turbo up to ``max_depth_mm``, black 0)."""
    scaled = np.clip(depth / max_depth_mm * 255.0, 0, 255).astype(np.uint8)
    colour = cv2.cvtColor(cv2.applyColorMap(scaled, cv2.COLORMAP_TURBO), cv2.COLOR_BGR2RGB)
    colour[depth <= 0] = 0
    return colour


def _label(image: np.ndarray, text: str) -> np.ndarray:
    labelled = image.copy()
    cv2.putText(labelled, text, (4, 14), _FONT, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
    return labelled


def contact_sheet(
    title: str,
    camera: Camera,
    frames: np.ndarray,
    depth: np.ndarray,
    calibration: np.ndarray,
    landmarks: pd.DataFrame,
    columns: int = 5,
    max_depth_mm: float = 40.0,
) -> np.ndarray:
    """Sheet RGB uint8: rows raw / undistorted (pinhole with ``f = fx``) / depth / calibration
    and landmark frames; ``frames: (N, H, W, 3)``, ``depth: (N, H, W)`` mm."""
    chosen = np.round(np.linspace(0, len(frames) - 1, columns)).astype(int)
    K_new = np.array(
        [
            [camera.fx, 0, (camera.width - 1) / 2],
            [0, camera.fx, (camera.height - 1) / 2],
            [0, 0, 1.0],
        ]
    )
    pinhole = Camera.pinhole(K_new, camera.width, camera.height)
    map_u, map_v = undistortion_maps(camera, pinhole)
    raw = [_label(frames[i], f"frame {i}") for i in chosen]
    undistorted = [
        _label(cv2.remap(frames[i], map_u, map_v, cv2.INTER_LINEAR), "undistorted") for i in chosen
    ]
    depths = [
        _label(depth_colour(depth[i], max_depth_mm), f"depth 0-{max_depth_mm:.0f} mm")
        for i in chosen
    ]
    extra = [
        _label(calibration[i], f"calibration {i}")
        for i in np.round(np.linspace(0, len(calibration) - 1, columns - 2)).astype(int)
    ]
    for frame in landmarks["frame"].unique()[:: max(1, landmarks["frame"].nunique() // 2)][:2]:
        image = frames[frame].copy()
        for row in landmarks[landmarks["frame"] == frame].itertuples():
            cv2.drawMarker(image, (round(row.u), round(row.v)), (0, 255, 0), cv2.MARKER_CROSS, 9, 1)
        extra.append(_label(image, f"landmarks, frame {frame}"))
    rows = [np.concatenate(row, axis=1) for row in (raw, undistorted, depths, extra)]
    width = max(row.shape[1] for row in rows)
    rows = [np.pad(row, ((0, 0), (0, width - row.shape[1]), (0, 0))) for row in rows]
    header = np.zeros((24, width, 3), dtype=np.uint8)
    cv2.putText(header, title, (6, 17), _FONT, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    return np.concatenate([header, *rows], axis=0)
