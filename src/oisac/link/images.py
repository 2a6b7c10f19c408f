"""Checking and converting camera images given to the receiver."""

from __future__ import annotations

import cv2
import numpy as np

from oisac.errors import InputError

__all__ = ["MAX_IMAGE_PIXELS", "MIN_IMAGE_SIDE", "GrayFrame"]

#: Least width and height of an image the receiver takes, pixels.
MIN_IMAGE_SIDE = 16
#: Most pixels (width x height) of an image the receiver takes: 4096 x 4096, 16.7 Mpx, eight
#: times a 1920 x 1080 camera. Larger images are refused before any conversion or allocation
#: (a 30000 x 30000 PNG would need gigabytes to turn grey and search).
MAX_IMAGE_PIXELS = 4096 * 4096


class GrayFrame:
    """A camera image, turned grey on demand: only a window of it, or all of it.

    Accepted: (H, W), (H, W, 1), (H, W, 3) BGR or (H, W, 4) BGRA arrays of uint8, uint16
    (full 16-bit range) or float32/float64 with values in [0, 1].

    Args:
        image: The camera image.
        max_pixels: Most pixels (width x height) accepted, checked before anything else is done
            with the image.

    Raises:
        InputError: Not an array, empty, too small or too large, a wrong shape or dtype, or
            float values outside [0, 1] or not finite.
    """

    def __init__(self, image: object, max_pixels: int = MAX_IMAGE_PIXELS) -> None:
        self._src = _as_uint8(image, max_pixels)
        self.shape: tuple[int, int] = (int(self._src.shape[0]), int(self._src.shape[1]))
        self._full: np.ndarray | None = self._src if self._src.ndim == 2 else None

    def full(self) -> np.ndarray:
        """The whole image in grey, (H, W) uint8, C-contiguous (converted once)."""
        if self._full is None:
            code = cv2.COLOR_BGR2GRAY if self._src.shape[2] == 3 else cv2.COLOR_BGRA2GRAY
            self._full = np.ascontiguousarray(cv2.cvtColor(self._src, code))
        return self._full

    def window(self, x0: int, y0: int, x1: int, y1: int) -> np.ndarray:
        """An (H, W) uint8 image that is grey inside ``[x0, x1) x [y0, y1)`` and black outside.

        A grey source, or one already converted whole, is returned whole instead.
        """
        if self._full is not None:
            return self._full
        out = np.zeros(self.shape, dtype=np.uint8)
        x0, y0 = max(x0, 0), max(y0, 0)
        x1, y1 = min(x1, self.shape[1]), min(y1, self.shape[0])
        if x1 > x0 and y1 > y0:
            code = cv2.COLOR_BGR2GRAY if self._src.shape[2] == 3 else cv2.COLOR_BGRA2GRAY
            out[y0:y1, x0:x1] = cv2.cvtColor(self._src[y0:y1, x0:x1], code)
        return out


def _as_uint8(image: object, max_pixels: int) -> np.ndarray:
    """The image as a C-contiguous uint8 array, (H, W) or (H, W, 3|4) (see :class:`GrayFrame`)."""
    if not isinstance(image, np.ndarray):
        raise InputError(f"image must be a numpy array, got {type(image).__name__}")
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] not in (3, 4)):
        raise InputError(f"image must have shape (H, W), (H, W, 3) or (H, W, 4), got {image.shape}")
    if image.shape[0] < MIN_IMAGE_SIDE or image.shape[1] < MIN_IMAGE_SIDE:
        raise InputError(f"image is too small: {image.shape[1]}x{image.shape[0]} px")
    if image.shape[0] * image.shape[1] > max_pixels:
        raise InputError(
            f"image is too large: {image.shape[1]}x{image.shape[0]} px is over the limit of "
            f"{max_pixels} pixels ({max_pixels / 1e6:.1f} Mpx)"
        )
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
    return np.ascontiguousarray(img)
