"""The follower meters its camera's exposure on the leader's screen, not on the room.

A camera's auto-exposure meters the whole scene. A bright screen in a dim room is then
clipped (its glow fills the one-module black rings, and both copies of the packet read white),
and a screen in front of a window is dark and low in contrast. On the wild camera model this is
about a third of the frames lost at 1.0 m. :class:`ExposureControl` closes a loop around the
camera instead, as machine-vision systems that read fiducials do:

- while a screen decodes, it sets a *manual* exposure from the one the camera reports for
  that image, scaled so that the bright end of the screen (its ``percentile``-th grey level)
  lands on ``target_level``; a screen with more than ``clip_fraction`` of its pixels clipped
  gets ``clip_step`` of the exposure;
- a screen found but not decoded (``RxResult.points`` without a packet: a clipped or dark
  leader, or a look-alike) is metered only once no packet has decoded for ``hold_frames``
  images, so that a poster or a second screen cannot steer the exposure away from a leader
  that reads;
- the lock outlives the last decoded packet by ``hold_frames`` images (a blurred or covered
  frame keeps it);
- with no screen, the camera's auto-exposure runs, with its target scaled in turn by the
  factors of ``bracket`` (exposure compensation), one image each, so that a screen the room's
  metering clips (or darkens) is caught by a shorter (or longer) exposure.

The controller sees only what a robot has: the image, the receiver's points and the exposure
the camera reports. On a robot the request goes to the camera driver (manual exposure and
exposure compensation are standard controls of UVC and OpenNI cameras); the wild harness
(:mod:`oisac.experiments.wild_point`, ``--exposure screen``) applies it to the wild camera.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import cv2
import numpy as np

from oisac.core.kinematics import check_positive
from oisac.errors import InputError

__all__ = ["ExposureControl", "ExposureParams", "ExposureRequest"]


@dataclass(frozen=True)
class ExposureParams:
    """Tuning values of :class:`ExposureControl` (frozen; checked on construction).

    Attributes:
        target_level: Grey level (0-255, gamma-encoded) the screen's bright end is put at;
            200 leaves headroom for glare and for a brighter next frame.
        percentile: Which percentile of the screen's pixels is its bright end (98: the white
            cells and marker squares, not a lamp's glint).
        clip_level: Grey level from which a pixel counts as clipped.
        clip_fraction: Share of clipped screen pixels from which the exposure is cut by
            ``clip_step`` (the bright end then says nothing of how far over it is).
        clip_step: Exposure factor applied to a clipped screen, (0, 1).
        max_step: Most one image changes the exposure by, either way (> 1): a misread or a
            screen half covered cannot throw the exposure far.
        gamma: Encoding gamma the grey levels are undone with (2.2: sRGB, as webcams and the
            Kinect's RGB stream encode).
        hold_frames: Images after the last decoded packet that are still taken with its manual
            exposure: the control gives the exposure back to the camera (and meters a screen
            that does not decode) on the ``hold_frames``-th image in a row without a packet.
        bracket: Auto-exposure target factors tried in turn, one image each, while no screen
            is found (1.0: the camera's own metering).
        min_pixels: Fewest screen pixels metered; a smaller screen leaves the exposure as it is.
        max_time_ms: Longest exposure time a manual request asks for, ms; the rest of the
            exposure is gain. 8 ms is half a 60 Hz refresh: a shorter exposure catches fewer
            of the screen's changes (a frame exposed across one blends two packets) and
            smears less under motion, at the price of the gain's noise.
    """

    target_level: float = 200.0
    percentile: float = 98.0
    clip_level: int = 250
    clip_fraction: float = 0.02
    clip_step: float = 0.5
    max_step: float = 2.0
    gamma: float = 2.2
    hold_frames: int = 10
    bracket: tuple[float, ...] = (1.0, 0.25, 1.0, 2.5)
    min_pixels: int = 20
    max_time_ms: float = 8.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            values = value if f.name == "bracket" else (value,)
            for v in values:
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                    raise InputError(f"ExposureParams.{f.name} must be finite numbers, got {value!r}")
        checks = {
            "target_level": 1.0 <= self.target_level <= 255.0,
            "percentile": 50.0 <= self.percentile <= 100.0,
            "clip_level": 1 <= self.clip_level <= 255,
            "clip_fraction": 0.0 < self.clip_fraction < 1.0,
            "clip_step": 0.0 < self.clip_step < 1.0,
            "max_step": self.max_step > 1.0,
            "gamma": 1.0 <= self.gamma <= 3.0,
            "hold_frames": self.hold_frames >= 0 and float(self.hold_frames).is_integer(),
            "bracket": len(self.bracket) >= 1 and all(0.01 <= b <= 100.0 for b in self.bracket),
            "min_pixels": self.min_pixels >= 1 and float(self.min_pixels).is_integer(),
            "max_time_ms": 0.01 <= self.max_time_ms <= 1000.0,
        }
        for name, ok in checks.items():
            if not ok:
                raise InputError(f"ExposureParams.{name} is out of range: {getattr(self, name)!r}")


@dataclass(frozen=True)
class ExposureRequest:
    """What the camera should do for the next image.

    Attributes:
        manual: True: a manual exposure of ``value``; False: the camera's auto-exposure, its
            target scaled by ``value`` (exposure compensation; 1.0 is the camera's own).
        value: The exposure (the camera's own unit, exposure time in ms times gain, as it
            reports it), or the compensation factor.
        time_ms: With ``manual``, the exposure time to set, ms (the gain is then
            ``value / time_ms``; a camera whose gain cannot reach that lengthens the time); None
            lets the camera split the exposure, and is the only value an automatic request has.
    """

    manual: bool
    value: float
    time_ms: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.manual, bool):
            raise InputError(f"ExposureRequest.manual must be True or False, got {self.manual!r}")
        v = check_positive("ExposureRequest.value", self.value)
        t = self.time_ms
        if t is None:
            return
        if not self.manual:
            raise InputError("ExposureRequest.time_ms is for manual requests only")
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not (math.isfinite(t) and 0 < t <= v):
            raise InputError(f"ExposureRequest.time_ms must be in (0, value], got {t!r}")


class ExposureControl:
    """Meters the camera's exposure on the screen the receiver found (see the module doc).

    Args:
        params: Tuning values.
    """

    def __init__(self, params: ExposureParams | None = None) -> None:
        if params is not None and not isinstance(params, ExposureParams):
            raise InputError(f"params must be ExposureParams, got {type(params).__name__}")
        self.params = params or ExposureParams()
        self._locked: float | None = None
        self._missed = self.params.hold_frames  # images in a row without a decoded packet
        self._turn = 0

    def reset(self) -> None:
        """Forget the lock: back to the camera's own auto-exposure."""
        self._locked, self._missed, self._turn = None, self.params.hold_frames, 0

    @property
    def locked(self) -> bool:
        """A manual exposure is held."""
        return self._locked is not None

    def request(self) -> ExposureRequest:
        """The exposure to use for the next image."""
        if self._locked is not None:
            return ExposureRequest(True, self._locked, min(self._locked, self.params.max_time_ms))
        return ExposureRequest(False, self.params.bracket[self._turn % len(self.params.bracket)])

    def update(self, gray: np.ndarray, points: np.ndarray | None, exposure: float, decoded: bool) -> None:
        """Take one image's outcome.

        Args:
            gray: (H, W) uint8 grey image the receiver read.
            points: (4, 2) marker centres A, B, C, D the receiver found (raw pixels), or None.
            exposure: The exposure the camera reports for this image (> 0, its own unit).
            decoded: The receiver accepted the packet of the screen at ``points``.

        Raises:
            InputError: A wrong image, points or exposure.
        """
        if not isinstance(gray, np.ndarray) or gray.ndim != 2 or gray.dtype != np.uint8 or gray.size == 0:
            raise InputError("the exposure control needs a non-empty (H, W) uint8 grey image")
        if not isinstance(decoded, (bool, np.bool_)):
            raise InputError(f"decoded must be True or False, got {decoded!r}")
        used = check_positive("the camera's exposure", exposure)
        pts = None if points is None else np.asarray(points, dtype=np.float64)
        if pts is not None and (pts.shape != (4, 2) or not np.isfinite(pts).all()):
            raise InputError(f"the screen's points must be a finite (4, 2) array, got shape {pts.shape}")
        hold = self.params.hold_frames
        self._missed = 0 if decoded else self._missed + 1
        if pts is not None and (decoded or self._missed >= hold):
            factor = self._factor(gray, pts)
            if factor is not None:
                self._locked = used * factor
        elif self._locked is not None and self._missed >= hold:
            self._locked, self._turn = None, 0
        elif self._locked is None:
            self._turn += 1

    def _factor(self, gray: np.ndarray, points: np.ndarray) -> float | None:
        """The exposure factor that puts the screen's bright end on the target, or None."""
        p = self.params
        # A, B, D, C: round the panel (clipped first, so that far-off points cannot wrap int32)
        polygon = np.round(np.clip(points[[0, 1, 3, 2]], -1e6, 1e6)).astype(np.int32)
        x0, y0 = np.maximum(polygon.min(axis=0), 0)
        x1, y1 = np.minimum(polygon.max(axis=0) + 1, [gray.shape[1], gray.shape[0]])
        if x1 <= x0 or y1 <= y0:
            return None
        mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
        cv2.fillConvexPoly(mask, polygon - [x0, y0], 255)
        roi = np.ascontiguousarray(gray[y0:y1, x0:x1])
        counts = cv2.calcHist([roi], [0], mask, [256], [0, 256]).ravel()  # a histogram: ~0.05 ms
        total = float(counts.sum())
        if total < p.min_pixels:
            return None
        if float(counts[p.clip_level :].sum()) > p.clip_fraction * total:
            return p.clip_step
        # the grey level at the percentile: the first whose cumulative count reaches it
        level = int(np.searchsorted(np.cumsum(counts), p.percentile / 100.0 * total))
        bright = float(max(min(level, 255), 1))
        return float(np.clip((p.target_level / bright) ** p.gamma, 1.0 / p.max_step, p.max_step))
