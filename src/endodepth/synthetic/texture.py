"""Tissue-like albedo texture: pink mucosa with mottle, a branching vessel network, fine glands,
and weak-texture areas where the vessels fade out.

The texture is an RGB image indexed by the surface coordinates of the cavity: row = arc length
``s / texel_mm``, column = ``theta / (2 pi) * columns``; it is periodic in theta. A mip pyramid
lets the renderer filter it to the footprint of a pixel, as a lens integrates over a pixel.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["Texture", "make_slopes", "make_texture", "periodic_noise"]

MUCOSA_RGB = np.array([0.86, 0.52, 0.46], dtype=np.float32)
VESSEL_RGB = np.array([0.42, 0.07, 0.09], dtype=np.float32)
_SAMPLE_COLUMNS = 1024  # cv2.remap needs images narrower than 32767


@dataclass(frozen=True)
class Texture:
    """Mip pyramid of a texture; ``levels[0]: (rows, columns, C)`` float32 (C = 3 for albedo in
    [0, 1], 2 for surface slopes)."""

    levels: tuple[np.ndarray, ...]
    texel_mm: float

    def sample(self, s: np.ndarray, theta: np.ndarray, footprint_mm: np.ndarray) -> np.ndarray:
        """Values ``(N, C)`` at surface coordinates ``s, theta: (N,)`` (mm, rad) filtered to
        ``footprint_mm: (N,)``, the size of the pixel on the surface (trilinear mip mapping)."""
        count = len(s)
        rows = -(-count // _SAMPLE_COLUMNS)
        columns = self.levels[0].shape[1]

        def grid(values: np.ndarray) -> np.ndarray:
            padded = np.zeros(rows * _SAMPLE_COLUMNS, dtype=np.float32)
            padded[:count] = np.nan_to_num(values)
            return padded.reshape(rows, _SAMPLE_COLUMNS)

        row = grid(s / self.texel_mm)
        column = grid(theta * (columns / (2.0 * np.pi)))
        level = np.log2(np.maximum(grid(footprint_mm) / self.texel_mm, 1e-6))
        level = np.clip(level, 0.0, len(self.levels) - 1.0)
        channels = self.levels[0].shape[2]
        result = np.zeros((rows, _SAMPLE_COLUMNS, channels), dtype=np.float32)
        for index, image in enumerate(self.levels):
            weight = np.clip(1.0 - np.abs(level - index), 0.0, 1.0)
            if not weight.any():
                continue
            scale = 0.5**index
            sampled = cv2.remap(
                image,
                (column + 0.5) * scale - 0.5,
                (row + 0.5) * scale - 0.5,
                interpolation=cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_WRAP,
            )
            result += weight[..., None] * sampled.reshape(result.shape)
        return result.reshape(-1, channels)[:count]


def periodic_noise(
    rng: np.random.Generator, shape: tuple[int, int], wavelength_texels: float
) -> np.ndarray:
    """Gaussian-filtered white noise ``shape`` (periodic in both axes), zero mean, unit std."""
    white = rng.standard_normal(shape)
    fy = np.fft.fftfreq(shape[0])[:, None]
    fx = np.fft.rfftfreq(shape[1])[None, :]
    sigma = 1.0 / wavelength_texels
    spectrum = np.fft.rfft2(white) * np.exp(-0.5 * (fx**2 + fy**2) / sigma**2)
    noise = np.fft.irfft2(spectrum, s=shape)
    return ((noise - noise.mean()) / noise.std()).astype(np.float32)


def _vessel_paths(
    rng: np.random.Generator, start: np.ndarray, heading: float, thickness: float, steps: int
) -> list[tuple[np.ndarray, float]]:
    """A meandering vessel as a random walk and its branches: list of (points (n, 2), thickness)."""
    turn = np.cumsum(rng.normal(0.0, 0.12, steps)) + heading
    step = rng.uniform(2.0, 4.0)
    points = start + np.cumsum(step * np.stack([np.cos(turn), np.sin(turn)], -1), axis=0)
    paths = [(points, thickness)]
    if thickness > 1.2 and steps > 20:
        for _ in range(rng.poisson(steps / 40.0)):
            at = int(rng.integers(5, steps - 5))
            side = rng.choice([-1.0, 1.0]) * rng.uniform(0.4, 1.1)
            child = int(steps * rng.uniform(0.3, 0.7))
            paths += _vessel_paths(rng, points[at], turn[at] + side, thickness * 0.65, child)
    return paths


def _vessel_mask(rng: np.random.Generator, rows: int, columns: int, count: int) -> np.ndarray:
    """Vessel darkness ``(rows, columns)`` in [0, 1], periodic in columns (drawn with a margin
    that is folded back onto the other side)."""
    margin = columns // 4
    canvas = np.zeros((rows, columns + 2 * margin), dtype=np.float32)
    for _ in range(count):
        start = np.array([rng.uniform(margin, columns + margin), rng.uniform(0, rows)])
        thickness = float(rng.choice([1.0, 1.5, 2.5, 4.0, 6.0], p=[0.3, 0.3, 0.2, 0.13, 0.07]))
        strength = rng.uniform(0.45, 1.0)
        steps = int(rng.integers(30, 160))
        for points, width in _vessel_paths(rng, start, rng.uniform(0, 2 * np.pi), thickness, steps):
            line = np.round(points * 16).astype(np.int32).reshape(-1, 1, 2)
            cv2.polylines(
                canvas,
                [line],
                False,
                float(strength * min(1.0, 0.5 + width / 4.0)),
                max(1, int(round(width))),
                cv2.LINE_AA,
                shift=4,
            )
    canvas = cv2.GaussianBlur(canvas, (0, 0), 0.8)
    folded = canvas[:, margin : margin + columns].copy()
    folded[:, -margin:] = np.maximum(folded[:, -margin:], canvas[:, :margin])
    folded[:, :margin] = np.maximum(folded[:, :margin], canvas[:, margin + columns :])
    return np.clip(folded, 0.0, 1.0)


def make_texture(
    rng: np.random.Generator,
    length_mm: float,
    columns: int = 1024,
    texel_mm: float = 0.04,
    vessels_per_cm2: float = 28.0,
    levels: int = 6,
    mucosa_rgb: tuple[float, float, float] = tuple(MUCOSA_RGB.tolist()),
) -> Texture:
    """Random tissue texture for a cavity of centreline length ``length_mm``.

    Mottle (wavelengths ~2 mm and ~0.4 mm), glands (fine speckle), vessels (dark red, 0.04 to
    0.25 mm wide, branching) whose contrast is modulated by a smooth field that leaves about a
    fifth of the surface weakly textured.
    """
    rows = int(np.ceil(length_mm / texel_mm)) + 1
    shape = (rows, columns)
    coarse = periodic_noise(rng, (rows // 8, columns // 8), 6.0)
    coarse = cv2.resize(coarse, (columns, rows), interpolation=cv2.INTER_CUBIC)
    medium = periodic_noise(rng, shape, 10.0)
    fine = periodic_noise(rng, shape, 1.5)
    visibility = periodic_noise(rng, (rows // 16, columns // 16), 4.0)
    visibility = cv2.resize(visibility, (columns, rows), interpolation=cv2.INTER_CUBIC)
    visibility = np.clip((visibility + 0.85) / 1.2, 0.0, 1.0)
    area_cm2 = rows * columns * texel_mm**2 / 100.0
    vessels = _vessel_mask(rng, rows, columns, int(vessels_per_cm2 * area_cm2)) * visibility
    brightness = 1.0 + 0.12 * coarse + 0.07 * medium + 0.05 * fine * visibility
    hue = 0.04 * coarse[..., None] * np.array([1.0, -1.0, -0.5], dtype=np.float32)
    albedo = (np.asarray(mucosa_rgb, dtype=np.float32) + hue) * brightness[..., None]
    albedo *= 1.0 - vessels[..., None] * (1.0 - VESSEL_RGB)
    albedo = np.clip(albedo, 0.0, 1.0).astype(np.float32)
    pyramid = [albedo]
    for _ in range(levels - 1):
        pyramid.append(cv2.pyrDown(pyramid[-1], borderType=cv2.BORDER_WRAP))
    return Texture(levels=tuple(pyramid), texel_mm=texel_mm)


def make_slopes(
    rng: np.random.Generator,
    length_mm: float,
    columns: int = 1024,
    texel_mm: float = 0.04,
    slope: float = 0.3,
    levels: int = 6,
) -> Texture:
    """Micro-relief of the wet mucosa: surface slopes ``(rows, columns, 2)`` along (s, theta),
    noise at ~0.3 mm and ~1 mm with RMS ``slope``; it breaks the specular highlight into the
    small moving glints of real endoscopy."""
    rows = int(np.ceil(length_mm / texel_mm)) + 1
    fine = [periodic_noise(rng, (rows, columns), 8.0) for _ in range(2)]
    coarse = [periodic_noise(rng, (rows, columns), 25.0) for _ in range(2)]
    slopes = np.stack([0.6 * f + 0.8 * c for f, c in zip(fine, coarse, strict=True)], axis=-1)
    pyramid = [(slope * slopes).astype(np.float32)]
    for _ in range(levels - 1):
        pyramid.append(cv2.pyrDown(pyramid[-1], borderType=cv2.BORDER_WRAP))
    return Texture(levels=tuple(pyramid), texel_mm=texel_mm)
