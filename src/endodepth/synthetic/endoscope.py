"""Random endoscope cameras: intrinsics, radial-tangential distortion and the field-of-view circle.

Each synthetic subject is filmed by its own endoscope. The distortion is strong barrel
distortion with ``k2 > 0.45 k1^2`` so that it is monotonic in the radius everywhere (invertible
over the whole sensor, as a real calibrated lens is over its field of view); ``k3 = 0``.
"""

from __future__ import annotations

import numpy as np

from endodepth.camera import Camera

__all__ = ["make_endoscope"]


def make_endoscope(
    rng: np.random.Generator,
    width: int,
    height: int,
    focal_range: tuple[float, float] = (150.0, 172.0),
    k1_range: tuple[float, float] = (-0.34, -0.22),
    fov_radius_range: tuple[float, float] = (0.44, 0.48),
) -> Camera:
    """A random endoscope camera for ``width x height`` frames.

    ``fx`` is drawn from ``focal_range`` (pixels at a width of 320; the default gives about
    100-110 degrees of view), the radial ``k1`` from ``k1_range`` and the field-of-view radius
    from ``fov_radius_range`` (a fraction of the width; above half the height the circle is cut by the top
    and bottom of the frame).
    """
    scale = width / 320.0
    fx = rng.uniform(*focal_range) * scale
    fy = fx * rng.uniform(0.995, 1.005)
    cx = (width - 1) / 2.0 + rng.uniform(-5.0, 5.0) * scale
    cy = (height - 1) / 2.0 + rng.uniform(-5.0, 5.0) * scale
    k1 = rng.uniform(*k1_range)
    k2 = 0.45 * k1**2 * rng.uniform(1.4, 2.0)
    p1, p2 = rng.uniform(-0.0015, 0.0015, size=2)
    fov_centre = (cx + rng.uniform(-3.0, 3.0) * scale, cy + rng.uniform(-3.0, 3.0) * scale)
    fov_radius = rng.uniform(*fov_radius_range) * width
    return Camera(
        width=width,
        height=height,
        fx=float(fx),
        fy=float(fy),
        cx=float(cx),
        cy=float(cy),
        distortion=(float(k1), float(k2), float(p1), float(p2), 0.0),
        fov_centre=(float(fov_centre[0]), float(fov_centre[1])),
        fov_radius=float(fov_radius),
    )
