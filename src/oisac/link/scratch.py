"""Work images kept from one camera image to the next, so that a search does not fault them in.

A cold search makes a dozen full-size work images (the low-contrast pass alone four float
images of 1.2 MB each for a 640 x 480 frame). Made new for every image, each is fresh memory
that the kernel maps page by page on first touch: on the fuzz campaign's slowest frames, 1,200
to 1,500 page faults, about a fifth of their decoding time on this project's virtual machine.
A receiver owns one :class:`Scratch` and hands it down; the binarisations write into its
images instead. Nothing that leaves a search (candidates, contours, results) refers to them.
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np

__all__ = ["Scratch"]


class Scratch:
    """Reusable work images, one per slot name, shape and dtype.

    Args:
        max_bytes: Most bytes held; past it the images used least recently are dropped (a
            640 x 480 cold search holds about 7 MB; images of another size, as from a
            camera that changes resolution, must not make the store grow).
        min_elements: Smaller images are not held: they come from memory already mapped.
    """

    def __init__(self, max_bytes: int = 32 << 20, min_elements: int = 1 << 15) -> None:
        self._max = max_bytes
        self._min = min_elements
        self._images: OrderedDict[tuple[str, tuple[int, ...], str], np.ndarray] = OrderedDict()
        self._bytes = 0

    def take(self, slot: str, shape: tuple[int, ...], dtype: type[np.generic]) -> np.ndarray:
        """An image of ``shape`` and ``dtype`` for ``slot``, its content undefined.

        The same slot gives the same image back until the next call for it: a caller uses one
        slot per image it needs at the same time.
        """
        count = 1
        for side in shape:
            count *= side
        if count < self._min:
            return np.empty(shape, dtype)
        key = (slot, shape, np.dtype(dtype).str)
        image = self._images.get(key)
        if image is not None:
            self._images.move_to_end(key)
            return image
        image = np.empty(shape, dtype)
        if image.nbytes > self._max:
            return image
        while self._bytes + image.nbytes > self._max:
            self._bytes -= self._images.popitem(last=False)[1].nbytes
        self._images[key] = image
        self._bytes += image.nbytes
        return image

    def held_bytes(self) -> int:
        """Bytes of the images held."""
        return self._bytes
