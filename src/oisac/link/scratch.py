"""Work images kept from one camera image to the next, so that a search does not fault them in.

A cold search makes a dozen full-size work images (the low-contrast pass alone four float
images of 1.2 MB each for a 640 x 480 frame). Made new for every image, each is fresh memory
that the kernel maps page by page on first touch: on the fuzz campaign's slowest frames, 1,200
to 1,500 page faults, about a fifth of their decoding time on this project's virtual machine.
A receiver owns one :class:`Scratch` and hands it down; the binarisations write into its
images instead. Nothing that leaves a search (candidates, contours, results) refers to them.
"""

from __future__ import annotations

import math
from collections import OrderedDict

import numpy as np

__all__ = ["Scratch"]


class Scratch:
    """Reusable work images, one per slot name, shape and dtype.

    Args:
        max_shapes: Most image shapes held; past it the images of the shape used least
            recently are dropped. A cold search uses two (the image's, and one pixel less
            each way for the corner tests), its degraded mode's window two more: images of
            other sizes (a camera that changes resolution, a caller's odd arrays) must not
            make the store grow. A 640 x 480 cold search holds about 7 MB.
        min_elements: Smaller images are not held: they come from memory already mapped.
    """

    def __init__(self, max_shapes: int = 4, min_elements: int = 1 << 15) -> None:
        self._max = max_shapes
        self._min = min_elements
        self._images: OrderedDict[tuple[int, ...], dict[tuple[str, str], np.ndarray]] = OrderedDict()

    def take(self, slot: str, shape: tuple[int, ...], dtype: type[np.generic]) -> np.ndarray:
        """An image of ``shape`` and ``dtype`` for ``slot``, its content undefined.

        The same slot gives the same image back until the next call for it: a caller uses one
        slot per image it needs at the same time.
        """
        if math.prod(shape) < self._min:
            return np.empty(shape, dtype)
        images = self._images.get(shape)
        if images is None:
            if len(self._images) >= self._max:
                self._images.popitem(last=False)
            images = self._images[shape] = {}
        else:
            self._images.move_to_end(shape)
        key = (slot, np.dtype(dtype).str)
        image = images.get(key)
        if image is None:
            image = images[key] = np.empty(shape, dtype)
        return image

    def held_bytes(self) -> int:
        """Bytes of the images held."""
        return sum(image.nbytes for images in self._images.values() for image in images.values())
