"""A full-screen window that shows screen frames (Tk; frames may come from any thread)."""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["FullScreenWindow"]


class FullScreenWindow:
    """Full-screen Tk window on the default display; :meth:`show` is thread-safe.

    Tk must run in the thread that created the window, so :meth:`run_until` is called from
    the main thread and polls for the newest frame.
    """

    def __init__(self, title: str = "oisac") -> None:
        import tkinter as tk

        from PIL import Image, ImageTk

        self._tk, self._image, self._imagetk = tk, Image, ImageTk
        self.root = tk.Tk()
        self.root.title(title)
        self.root.configure(background="black", cursor="none")
        self.root.attributes("-fullscreen", True)
        self.label = tk.Label(self.root, background="black", borderwidth=0)
        self.label.pack(fill="both", expand=True)
        self._pending: np.ndarray | None = None
        self._lock = threading.Lock()
        self._photo: Any = None
        self.shown = 0

    def show(self, frame: np.ndarray) -> None:
        """Queue ``frame`` ((H, W) or (H, W, 3) uint8) to be shown at the next poll."""
        with self._lock:
            self._pending = frame.copy()

    def poll(self) -> None:
        """Show the newest queued frame, scaled to the window if it differs in size."""
        with self._lock:
            frame, self._pending = self._pending, None
        if frame is not None:
            img = self._image.fromarray(frame if frame.ndim == 2 else frame[:, :, ::-1])
            w, h = self.root.winfo_width(), self.root.winfo_height()
            if w > 1 and h > 1 and (w, h) != img.size:
                img = img.resize((w, h), self._image.Resampling.NEAREST)
            self._photo = self._imagetk.PhotoImage(img)
            self.label.configure(image=self._photo)
            self.shown += 1
        self.root.update()

    def run_until(self, stop: Callable[[], bool], period_s: float = 0.005) -> None:
        """Poll until ``stop()`` is true, then close the window."""
        import time

        while not stop():
            self.poll()
            time.sleep(period_s)
        self.root.destroy()
