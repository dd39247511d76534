"""The endoscope's image formation after the optics: auto exposure, vignetting, sensor noise,
gamma, 8-bit quantisation and the black border outside the circular field of view."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from endodepth.camera import Camera
from endodepth.geometry import pixel_grid

__all__ = ["Sensor"]


@dataclass
class Sensor:
    """Turns linear radiance ``(H, W, 3)`` into 8-bit RGB frames ``(H, W, 3)``.

    ``vignetting``: relative loss at the field-of-view edge (``1 - v rho^2``, rho = radius /
    FoV radius); noise variance ``shot * I + read^2`` on the linear signal I in [0, 1];
    ``target``: auto exposure puts the 90th percentile of the FoV luminance there, smoothed
    over frames with rate ``adaptation``.
    """

    camera: Camera
    vignetting: float = 0.35
    shot: float = 2.5e-4
    read: float = 4e-3
    gamma: float = 2.2
    target: float = 0.55
    adaptation: float = 0.3
    exposure: float | None = None

    def __post_init__(self) -> None:
        uv = pixel_grid(self.camera.height, self.camera.width)
        rho = np.linalg.norm(uv - np.asarray(self.camera.fov_centre), axis=-1)
        rho /= self.camera.fov_radius
        self.fov = rho <= 1.0
        self._vignette = (1.0 - self.vignetting * np.minimum(rho, 1.0) ** 2).astype(np.float32)
        edge = (1.0 - rho) * self.camera.fov_radius / 1.5  # black from the FoV circle on
        self._border = np.clip(edge, 0.0, 1.0).astype(np.float32)

    def capture(self, radiance: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """One frame: ``radiance: (H, W, 3)`` float -> ``(H, W, 3)`` uint8 RGB."""
        luminance = radiance[self.fov] @ np.array([0.299, 0.587, 0.114], dtype=np.float32)
        wanted = self.target / max(float(np.percentile(luminance, 90)), 1e-12)
        if self.exposure is None:
            self.exposure = wanted
        self.exposure *= (wanted / self.exposure) ** self.adaptation
        signal = radiance * (self.exposure * self._vignette)[..., None]
        noise = np.sqrt(self.shot * np.clip(signal, 0.0, None) + self.read**2)
        signal = signal + noise * rng.standard_normal(signal.shape, dtype=np.float32)
        encoded = np.clip(signal, 0.0, 1.0) ** (1.0 / self.gamma) * self._border[..., None]
        return np.round(encoded * 255.0).astype(np.uint8)
