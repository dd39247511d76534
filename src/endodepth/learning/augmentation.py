"""Photometric data augmentation of training frames (paper, "Experiment Setup").

Random brightness, contrast, gamma, HSV shift, Gaussian or motion blur, JPEG compression and
Gaussian noise (albumentations); no geometric augmentation, so that poses, intrinsics and the
sparse maps stay valid. Each frame of a pair is augmented independently. Pixels outside the
field of view are set back to black.
"""

from __future__ import annotations

import albumentations as A
import numpy as np

__all__ = ["augment_frame", "photometric_augmentation"]


def photometric_augmentation() -> A.Compose:
    """The augmentation pipeline; seed it per frame with ``set_random_seed``."""
    return A.Compose(
        [
            A.RandomBrightnessContrast(brightness_limit=0.2, contrast_limit=0.2, p=0.5),
            A.RandomGamma(gamma_limit=(80, 120), p=0.5),
            A.HueSaturationValue(hue_shift_limit=10, sat_shift_limit=20, val_shift_limit=10, p=0.5),
            A.OneOf(
                [A.GaussianBlur(blur_limit=(3, 5), p=1.0), A.MotionBlur(blur_limit=(3, 5), p=1.0)],
                p=0.3,
            ),
            A.ImageCompression(quality_range=(50, 95), p=0.3),
            A.GaussNoise(std_range=(0.01, 0.04), p=0.3),
        ]
    )


def _seed(transform: A.BasicTransform | A.BaseCompose, rng: np.random.Generator) -> None:
    """Give every transform its own seed (``Compose.set_random_seed`` gives all the same one,
    which makes their random draws, e.g. whether each applies, identical)."""
    transform.set_random_seed(int(rng.integers(2**31)))
    for child in getattr(transform, "transforms", []):
        _seed(child, rng)


def augment_frame(
    pipeline: A.Compose, image: np.ndarray, mask: np.ndarray, seed: int
) -> np.ndarray:
    """Augment ``image: (H, W, 3)`` uint8 deterministically from ``seed``; keeps the black border.

    ``mask: (H, W)`` bool field of view. Returns a new ``(H, W, 3)`` uint8 array.
    """
    _seed(pipeline, np.random.default_rng(seed))
    augmented = pipeline(image=np.ascontiguousarray(image))["image"]
    return np.where(mask[..., None], augmented, 0).astype(np.uint8)
