"""Checking and converting camera images given to the receiver."""

from __future__ import annotations

import cv2
import numpy as np

from oisac.errors import InputError

__all__ = ["MIN_IMAGE_SIDE", "as_gray"]

MIN_IMAGE_SIDE = 16


def as_gray(image: object) -> np.ndarray:
    """Return a C-contiguous (H, W) uint8 grey view or copy of a camera image.

    Accepted: (H, W), (H, W, 1), (H, W, 3) BGR or (H, W, 4) BGRA arrays of uint8, uint16
    (full 16-bit range) or float32/float64 with values in [0, 1].

    Raises:
        InputError: Not an array, empty, too small, a wrong shape or dtype, or float values
            outside [0, 1] or not finite.
    """
    if not isinstance(image, np.ndarray):
        raise InputError(f"image must be a numpy array, got {type(image).__name__}")
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] not in (3, 4)):
        raise InputError(f"image must have shape (H, W), (H, W, 3) or (H, W, 4), got {image.shape}")
    if image.shape[0] < MIN_IMAGE_SIDE or image.shape[1] < MIN_IMAGE_SIDE:
        raise InputError(f"image is too small: {image.shape[1]}x{image.shape[0]} px")
    if image.dtype == np.uint8:
        img = image
    elif image.dtype == np.uint16:
        img = (image >> 8).astype(np.uint8)
    elif image.dtype in (np.float32, np.float64):
        if not np.isfinite(image).all():
            raise InputError("float image contains NaN or infinite values")
        if image.min() < 0 or image.max() > 1:
            raise InputError("float image values must lie in [0, 1]")
        img = np.round(image * 255).astype(np.uint8)
    else:
        raise InputError(f"image dtype must be uint8, uint16, float32 or float64, got {image.dtype}")
    if img.ndim == 3:
        code = cv2.COLOR_BGR2GRAY if img.shape[2] == 3 else cv2.COLOR_BGRA2GRAY
        img = cv2.cvtColor(np.ascontiguousarray(img), code)
    return np.ascontiguousarray(img)
