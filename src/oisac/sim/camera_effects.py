"""What a simulated camera frame is given and gives back: the effects of one capture, and the frame.

:class:`CameraEffects` holds the image effects of one capture (panel response, bezel, lens
blur, motion, noise, compression), each with its unit; :class:`CameraFrame` is one simulated
image with its ground truth. :class:`~oisac.sim.camera_model.CameraModel` renders with them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from oisac.errors import InputError

__all__ = ["MAX_MOTION_BLUR_PX", "CameraEffects", "CameraFrame"]

#: Longest motion blur a capture takes, camera px.
MAX_MOTION_BLUR_PX = 50.0

FloatArray = npt.NDArray[np.float64]
ByteArray = npt.NDArray[np.uint8]


def _real(value: object, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise InputError(f"CameraEffects.{name} must be a real number, got {value!r}")
    out = float(value)
    if not math.isfinite(out):
        raise InputError(f"CameraEffects.{name} must be finite, got {value!r}")
    return out


@dataclass(frozen=True)
class CameraEffects:
    """Optical, display and sensor effects of one capture.

    Attributes:
        defocus_sigma_px: Gaussian defocus std, camera px, in [0, 10]. On the panel this
            includes the renderer's own resampling blur (about 0.41 px).
        motion_blur_px: Length of a linear motion blur, camera px, in [0, ``MAX_MOTION_BLUR_PX``].
        motion_blur_angle: Image-plane direction of the motion blur, rad (0 = along +x).
        noise_sigma: Sensor noise std at mid-grey, grey levels, in [0, 50]. The variance grows
            linearly with the signal (shot noise): ``sigma**2 * (0.5 + I/256)``.
        jpeg_quality: JPEG quality in [1, 100], or None for no JPEG round trip.
        black_level: Grey level the camera records for screen black at normal view, [0, 254].
        white_level: Grey level for screen white at normal view, (black_level, 255].
        display_gamma: Screen response exponent at normal view, in [0.2, 5].
        oblique: Whether contrast falls and gamma rises with the viewing angle (LCD).
        bezel_m: Width of the dark bezel around the panel, metres, in [0, 0.2].
    """

    defocus_sigma_px: float = 0.5
    motion_blur_px: float = 0.0
    motion_blur_angle: float = 0.0
    noise_sigma: float = 2.0
    jpeg_quality: int | None = 90
    black_level: float = 25.0
    white_level: float = 230.0
    display_gamma: float = 1.0
    oblique: bool = True
    bezel_m: float = 0.008

    def __post_init__(self) -> None:
        ranges = {
            "defocus_sigma_px": (0.0, 10.0),
            "motion_blur_px": (0.0, MAX_MOTION_BLUR_PX),
            "motion_blur_angle": (-math.inf, math.inf),
            "noise_sigma": (0.0, 50.0),
            "black_level": (0.0, 254.0),
            "white_level": (1.0, 255.0),
            "display_gamma": (0.2, 5.0),
            "bezel_m": (0.0, 0.2),
        }
        for name, (lo, hi) in ranges.items():
            value = _real(getattr(self, name), name)
            if not lo <= value <= hi:
                raise InputError(f"CameraEffects.{name} must be in [{lo}, {hi}], got {value}")
            object.__setattr__(self, name, value)
        if self.white_level <= self.black_level:
            raise InputError(
                f"CameraEffects.white_level must be in (black_level={self.black_level}, 255], "
                f"got {self.white_level}"
            )
        q = self.jpeg_quality
        if q is not None:
            if isinstance(q, bool) or not isinstance(q, int | np.integer) or not 1 <= q <= 100:
                raise InputError(f"CameraEffects.jpeg_quality must be None or in [1, 100], got {q!r}")
            object.__setattr__(self, "jpeg_quality", int(q))
        if not isinstance(self.oblique, bool | np.bool_):
            raise InputError(f"CameraEffects.oblique must be a bool, got {self.oblique!r}")
        object.__setattr__(self, "oblique", bool(self.oblique))

    @classmethod
    def randomised(cls, rng: np.random.Generator) -> CameraEffects:
        """Effects drawn at random over a plausible range.

        Defocus U(0.3, 1.1) px, motion blur U(0, 3) px at a uniform angle, noise U(1, 4),
        JPEG quality 70..95, black level U(15, 40), white level U(190, 245); the rest default.

        Args:
            rng: Source of every random choice.
        """
        if not isinstance(rng, np.random.Generator):
            raise InputError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        return cls(
            defocus_sigma_px=float(rng.uniform(0.3, 1.1)),
            motion_blur_px=float(rng.uniform(0.0, 3.0)),
            motion_blur_angle=float(rng.uniform(0.0, math.pi)),
            noise_sigma=float(rng.uniform(1.0, 4.0)),
            jpeg_quality=int(rng.integers(70, 96)),
            black_level=float(rng.uniform(15.0, 40.0)),
            white_level=float(rng.uniform(190.0, 245.0)),
        )

    def response(self, theta: float) -> FloatArray:
        """Grey level the camera records for each screen value, before colour cast and noise.

        With ``oblique``, the white-black contrast shrinks by ``cos(theta)**0.5`` (0.71 at
        60 deg), a quarter of the lost contrast lifts the black level (backlight leakage), and
        the exponent grows to ``display_gamma * (1 + 0.6 * sin(theta)**2)``.

        Args:
            theta: Viewing angle between the screen normal and the line to the camera, rad.

        Returns:
            (256,) float64 grey levels for screen values 0..255.
        """
        black, span, gamma = self.black_level, self.white_level - self.black_level, self.display_gamma
        if self.oblique:
            t = min(abs(float(theta)), math.pi / 2)
            k = math.cos(t) ** 0.5
            black += 0.25 * (1.0 - k) * span
            span *= k
            gamma *= 1.0 + 0.6 * math.sin(t) ** 2
        x = np.arange(256, dtype=np.float64) / 255.0
        return black + span * x**gamma


@dataclass(frozen=True)
class CameraFrame:
    """One simulated camera image with its ground truth.

    Attributes:
        image: (H, W, 3) uint8 BGR camera image.
        points: (4, 2) float64 true raw pixel positions (with lens distortion) of the marker
            centres A, B, C, D; NaN for a marker behind the camera.
        screen_in_view: The panel's front faces the camera and all four panel corners are in
            front of the camera and inside the image.
        homography: 3x3 float64 map from screen pixels to ideal camera pixels.
    """

    image: ByteArray
    points: FloatArray
    screen_in_view: bool
    homography: FloatArray
