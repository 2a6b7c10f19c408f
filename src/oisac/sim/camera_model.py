"""Simulated follower camera: what the camera sees of the leader's screen.

Coordinates:

* Screen pixels are as in :class:`~oisac.link.layout.ScreenLayout`: origin at the top-left
  *corner* of the panel, x right, y down (so pixel ``(i, j)`` covers ``[j, j+1) x [i, i+1)``).
* Camera pixels are as in OpenCV: origin at the *centre* of the top-left pixel, x right, y down.
  "Ideal" pixels are pinhole pixels before lens distortion; "raw" pixels are what the sensor
  records. Without distortion the two are the same.
* Camera-frame points are in the optical frame (z forward, x right, y down), metres.
* Grey levels are 0..255.

The model is a pinhole camera looking at a flat LCD panel: the screen frame is warped into the
image with the plane's homography, passed through the panel's response (black and white level,
gamma, contrast and gamma shift with viewing angle, a mild colour cast), composited with a dark
bezel over a background, lens-distorted, blurred (defocus and linear motion), given sensor noise
and JPEG-compressed.
"""

from __future__ import annotations

import math
from collections.abc import Hashable

import cv2
import numpy as np
import numpy.typing as npt

from oisac.errors import InputError
from oisac.link.layout import ScreenLayout
from oisac.sensing.camera import CameraIntrinsics
from oisac.sensing.geometry import Mount, RelativePose, screen_points_camera, viewing_angle
from oisac.sim.backgrounds import BackgroundBank
from oisac.sim.camera_effects import CameraEffects, CameraFrame
from oisac.sim.raster import Z_NEAR, ScreenScaler, blend, clip_near, downscale, fixed_point, translation
from oisac.sim.sensor import Box, Flat, Sensor

__all__ = ["CameraEffects", "CameraFrame", "CameraModel"]

FloatArray = npt.NDArray[np.float64]
ByteArray = npt.NDArray[np.uint8]

#: Grid stride used to find the raw pixels that a distorted panel covers, px.
_GRID = 8
#: Grey level of the scene behind the screen when no background is given.
_MID_GREY = 128
#: The part of an image a capture drew nothing into.
_NOTHING: Box = (0, 0, 0, 0)


class CameraModel:
    """A simulated follower camera looking at the leader's screen.

    The model keeps work buffers and its random generator, so one instance must not be used
    from several threads at once. Every random choice (colour cast, noise, background) comes
    from ``rng``: the same seed and the same calls give identical images.

    Args:
        rng: Source of every random choice; the model keeps it.
        intrinsics: Camera intrinsics and distortion (SPEC default: 640x480, f = 500 px).
        layout: Screen layout (SPEC default).
        mount: Mounting geometry (SPEC default).
        backgrounds: Bank of background images of the camera's size; None gives mid-grey.
        varying: ``(x0, y0, x1, y1)`` screen px, or None: every screen captured with a
            ``screen_id`` is the same outside this box (a renderer's static frame with the data
            drawn into it), so their downscaled copies share the rest (the same values, faster).

    Raises:
        InputError: An argument has the wrong type, or the bank's size is not the image size.
    """

    def __init__(
        self,
        rng: np.random.Generator,
        intrinsics: CameraIntrinsics | None = None,
        layout: ScreenLayout | None = None,
        mount: Mount | None = None,
        backgrounds: BackgroundBank | None = None,
        varying: tuple[int, int, int, int] | None = None,
    ) -> None:
        if not isinstance(rng, np.random.Generator):
            raise InputError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        for value, cls, name in (
            (intrinsics, CameraIntrinsics, "intrinsics"),
            (layout, ScreenLayout, "layout"),
            (mount, Mount, "mount"),
            (backgrounds, BackgroundBank, "backgrounds"),
        ):
            if value is not None and not isinstance(value, cls):
                raise InputError(f"{name} must be a {cls.__name__} or None, got {value!r}")
        self.intrinsics = intrinsics or CameraIntrinsics.default()
        self.layout = layout or ScreenLayout()
        self.mount = mount or Mount()
        self.backgrounds = backgrounds
        w, h = self.intrinsics.width, self.intrinsics.height
        if backgrounds is not None and backgrounds.size != (w, h):
            raise InputError(
                f"backgrounds are {backgrounds.size[0]}x{backgrounds.size[1]}, the camera is {w}x{h}"
            )
        self._rng = rng
        #: Per-channel (B, G, R) gains of the screen's light: a mild white-balance cast.
        self.white_balance = np.array(
            [rng.uniform(0.97, 1.03), 1.0, rng.uniform(0.97, 1.03)], dtype=np.float64
        )
        gains = np.arange(256, dtype=np.float64)[:, None] * self.white_balance[None, :]
        cast = np.zeros((256, 4), dtype=np.uint8)  # B, G, R and a pad byte: one int32 per level
        cast[:, :3] = np.clip(np.rint(gains), 0, 255)
        self._cast_bgrx = cast.view(np.int32).ravel()
        self._sensor = Sensor(rng, w, h)  # draws the noise bank
        self._noisy = np.empty((h, w, 3), dtype=np.uint8)
        self._scene = np.empty((h, w, 3), dtype=np.uint8)  # the background drawn into
        self._screen_cache: dict[tuple[object, ...], tuple[np.ndarray, float, float]] = {}
        if varying is not None:
            x0, y0, x1, y1 = (int(v) for v in varying)
            varying = (x0, y0, x1, y1)
        self._scaler = ScreenScaler(varying)
        lay = self.layout
        self._panel_px = np.array(
            [[0, 0], [lay.width_px, 0], [lay.width_px, lay.height_px], [0, lay.height_px]],
            dtype=np.float64,
        )
        # ideal-pixel canvas the panel may be drawn on: the image, or what the lens sees of it
        self._canvas = (0.0, 0.0, float(w), float(h))
        self._map: tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]] | None = None
        if self.intrinsics.has_distortion:
            self._init_distortion()

    # ----------------------------------------------------------------------------- geometry

    def _init_distortion(self) -> None:
        """Precompute, for every raw pixel, its ideal pinhole position (``cv2.remap`` maps)."""
        w, h = self.intrinsics.width, self.intrinsics.height
        xs, ys = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        raw = np.stack([xs.ravel(), ys.ravel()], axis=1)
        ideal = self.intrinsics.undistort_points(raw).reshape(h, w, 2)
        lim = 2.0 * max(w, h)
        bad = ~np.all(np.isfinite(ideal), axis=2)
        bad |= (ideal[..., 0] < -lim) | (ideal[..., 0] > w + lim)
        bad |= (ideal[..., 1] < -lim) | (ideal[..., 1] > h + lim)
        ideal[bad] = -1e6  # remaps to the border: nothing of the panel lands there
        good = ideal[~bad]
        if len(good) == 0:
            raise InputError("intrinsics: the distortion model maps no pixel to a finite ray")
        self._canvas = (
            float(np.floor(good[:, 0].min())),
            float(np.floor(good[:, 1].min())),
            float(np.ceil(good[:, 0].max()) + 1),
            float(np.ceil(good[:, 1].max()) + 1),
        )
        self._map = (
            np.ascontiguousarray(ideal[..., 0], dtype=np.float32),
            np.ascontiguousarray(ideal[..., 1], dtype=np.float32),
        )
        gy = np.unique(np.r_[np.arange(0, h, _GRID), h - 1])
        gx = np.unique(np.r_[np.arange(0, w, _GRID), w - 1])
        self._grid_raw = np.stack(np.meshgrid(gx, gy), axis=2).astype(np.float64)
        self._grid_ideal = ideal[np.ix_(gy, gx)]
        steps = [np.linalg.norm(np.diff(self._grid_ideal, axis=a), axis=2) for a in (0, 1)]
        finite = [s[np.isfinite(s) & (s < lim)] for s in steps]
        self._grid_margin = 2.0 + max((float(f.max()) for f in finite if f.size), default=_GRID)

    def screen_homography(self, pose: RelativePose) -> FloatArray:
        """The 3x3 map from screen pixels to ideal camera pixels at ``pose``.

        Built in closed form from the plane's pose (valid even if part of the screen is behind
        the camera), normalised so that ``H[2, 2] = 1`` when that entry is nonzero.
        """
        return self._homography(self._plane(pose))

    def _homography(self, plane: FloatArray) -> FloatArray:
        hom = self.intrinsics.matrix @ plane
        if abs(hom[2, 2]) > 1e-12:
            hom = hom / hom[2, 2]
        return np.asarray(hom, dtype=np.float64)

    def _plane(self, pose: RelativePose) -> FloatArray:
        """Columns: camera-frame step per screen pixel along x, along y, and pixel (0, 0), m.

        :func:`screen_points_camera` is affine in the screen pixel, so ``plane @ [x, y, 1]``
        is exactly its value; one call per capture instead of one per point set.
        """
        base = screen_points_camera(
            pose, self.layout, self.mount, np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
        )
        return np.column_stack([base[1] - base[0], base[2] - base[0], base[0]])

    @staticmethod
    def _cam(plane: FloatArray, pts_px: FloatArray) -> FloatArray:
        """(N, 3) camera-frame points of (N, 2) screen pixels, metres."""
        return np.asarray(pts_px @ plane[:, :2].T + plane[:, 2], dtype=np.float64)

    def _max_scale(self, plane: FloatArray, pts3: FloatArray) -> tuple[float, float]:
        """Largest camera px per screen px along screen x and y at the polygon ``pts3``."""
        k, m = self.intrinsics, plane
        n, z = pts3[:, :2] / pts3[:, 2:3], pts3[:, 2]
        out = []
        for e in (m[:, 0], m[:, 1]):
            du = k.fx * (e[0] - n[:, 0] * e[2]) / z
            dv = k.fy * (e[1] - n[:, 1] * e[2]) / z
            out.append(float(np.hypot(du, dv).max()))
        return out[0], out[1]

    def project(self, pose: RelativePose, pts_px: npt.ArrayLike) -> FloatArray:
        """Raw image positions (with lens distortion) of screen pixels at ``pose``.

        Args:
            pose: Leader pose in the follower frame.
            pts_px: (N, 2) screen pixel coordinates.

        Returns:
            (N, 2) float64 raw camera pixels; NaN rows for points not in front of the camera.
        """
        pts = np.asarray(pts_px, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2:
            raise InputError(f"pts_px must have shape (N, 2), got {pts.shape}")
        return self._project(self._plane(pose), pts)

    def _project(self, plane: FloatArray, pts_px: FloatArray) -> FloatArray:
        cam = self._cam(plane, pts_px)
        out = np.full((len(cam), 2), np.nan, dtype=np.float64)
        front = cam[:, 2] > 0.0
        if np.any(front):
            out[front] = self.intrinsics.project(cam[front])
        return out

    def _ideal(self, cam: FloatArray) -> FloatArray:
        k = self.intrinsics
        return cam[:, :2] / cam[:, 2:3] * [k.fx, k.fy] + [k.cx, k.cy]

    def _in_view(self, plane: FloatArray, theta: float) -> bool:
        if theta >= math.pi / 2:
            return False
        cam = self._cam(plane, self._panel_px)
        if np.any(cam[:, 2] <= Z_NEAR):
            return False
        ideal = self._ideal(cam)
        x0, y0, x1, y1 = self._canvas
        if np.any((ideal < [x0, y0]) | (ideal > [x1 - 1, y1 - 1])):
            return False  # outside what the lens maps onto the sensor (no fold-back)
        raw = self.intrinsics.project(cam)
        w, h = self.intrinsics.width, self.intrinsics.height
        return bool(np.all((raw >= 0.0) & (raw <= [w - 1.0, h - 1.0])))

    # ---------------------------------------------------------------------------- rendering

    def capture(
        self,
        screen: np.ndarray,
        pose: RelativePose,
        effects: CameraEffects | None = None,
        background: np.ndarray | None = None,
        screen_id: Hashable | None = None,
    ) -> CameraFrame:
        """Simulate one camera frame of ``screen`` shown by the leader at ``pose``.

        Args:
            screen: (layout.height_px, layout.width_px) uint8 grey screen frame (0 black,
                255 white), e.g. from :class:`~oisac.link.transmitter.FrameRenderer`.
            pose: Leader pose in the follower frame F.
            effects: Optical, display and sensor effects (defaults if None).
            background: (H, W, 3) uint8 BGR scene behind the screen (not modified); if None,
                one from the bank, else mid-grey.
            screen_id: Set it to a value that changes whenever ``screen``'s content does, to
                reuse the screen's downscaled copy across frames (a video of a slowly moving
                screen): scale and viewing angle are then rounded to 2% and 0.5 degrees.

        Returns:
            The image and its ground truth.

        Raises:
            InputError: Wrong screen or background shape/dtype, or wrong argument types.
        """
        lay = self.layout
        if not isinstance(screen, np.ndarray) or screen.dtype != np.uint8:
            raise InputError(f"screen must be a uint8 numpy array, got {_describe(screen)}")
        if screen.shape != (lay.height_px, lay.width_px):
            raise InputError(
                f"screen must have shape ({lay.height_px}, {lay.width_px}) (grey), got {screen.shape}"
            )
        if not isinstance(pose, RelativePose):
            raise InputError(f"pose must be a RelativePose, got {pose!r}")
        eff = CameraEffects() if effects is None else effects
        if not isinstance(eff, CameraEffects):
            raise InputError(f"effects must be CameraEffects or None, got {effects!r}")
        img = self._background(background)
        flat = background is None and self.backgrounds is None  # mid-grey but for the panel
        theta = viewing_angle(pose, self.mount)
        plane = self._plane(pose)
        hom = self._homography(plane)
        points = self._project(plane, lay.marker_centres_px)
        in_view = self._in_view(plane, theta)
        box = self._draw_panel(img, screen, plane, hom, eff, theta, screen_id)
        img, known = self._sensor.blur(img, eff, Flat(_MID_GREY, box) if flat else None)
        # with JPEG the decoder allocates the result, so the noisy image can be a work buffer
        img = self._sensor.add_noise(img, eff, None if eff.jpeg_quality is None else self._noisy, known)
        if eff.jpeg_quality is not None:
            ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, eff.jpeg_quality])
            if not ok:  # pragma: no cover - OpenCV always encodes a valid uint8 image
                raise RuntimeError("JPEG encoding failed")
            img = np.asarray(cv2.imdecode(buf, cv2.IMREAD_COLOR), dtype=np.uint8)
        return CameraFrame(image=img, points=points, screen_in_view=in_view, homography=hom)

    def _background(self, background: np.ndarray | None) -> ByteArray:
        """The scene to draw the panel into: a work buffer (a capture's result never is one)."""
        w, h = self.intrinsics.width, self.intrinsics.height
        if background is not None:
            if (
                not isinstance(background, np.ndarray)
                or background.dtype != np.uint8
                or background.shape != (h, w, 3)
            ):
                raise InputError(
                    f"background must be a ({h}, {w}, 3) uint8 BGR array, got {_describe(background)}"
                )
            np.copyto(self._scene, background)
            return self._scene
        if self.backgrounds is not None:
            return self.backgrounds.sample(self._rng)
        self._scene.fill(_MID_GREY)
        return self._scene

    def _draw_panel(
        self,
        img: ByteArray,
        screen: np.ndarray,
        plane: FloatArray,
        hom: FloatArray,
        eff: CameraEffects,
        theta: float,
        screen_id: Hashable | None = None,
    ) -> Box:
        """Draw the bezel and the panel (or the panel's back) into ``img`` in place.

        Returns:
            The part of ``img`` it changed (empty if none).
        """
        lay = self.layout
        bx, by = eff.bezel_m / lay.pitch_x_m, eff.bezel_m / lay.pitch_y_m
        bezel_px = self._panel_px + np.array([[-bx, -by], [bx, -by], [bx, by], [-bx, by]])
        bezel3 = clip_near(self._cam(plane, bezel_px))
        if len(bezel3) < 3:
            return _NOTHING
        bezel = self._ideal(bezel3)
        cx0, cy0, cx1, cy1 = self._canvas
        x0 = int(max(cx0, math.floor(bezel[:, 0].min())))
        y0 = int(max(cy0, math.floor(bezel[:, 1].min())))
        x1 = int(min(cx1, math.ceil(bezel[:, 0].max()) + 1))
        y1 = int(min(cy1, math.ceil(bezel[:, 1].max()) + 1))
        if x1 <= x0 or y1 <= y0:
            return _NOTHING
        size = (x1 - x0, y1 - y0)
        origin = np.array([x0, y0], dtype=np.float64)
        bezel_grey = int(round(0.5 * eff.black_level))
        layer = np.full((size[1], size[0], 3), bezel_grey, dtype=np.uint8)
        if theta < math.pi / 2:  # the front faces the camera: draw the panel's content
            panel3 = clip_near(self._cam(plane, self._panel_px))
            if len(panel3) >= 3:
                scale_x, scale_y = self._max_scale(plane, panel3)
                small, sx, sy = self._small_screen(screen, scale_x, scale_y, eff, theta, screen_id)
                # small-image pixel -> screen px -> camera px -> ROI pixel
                h_roi = (
                    translation(-x0, -y0) @ hom @ np.diag([1.0 / sx, 1.0 / sy, 1.0]) @ translation(0.5, 0.5)
                )
                warped = cv2.warpPerspective(
                    small, h_roi, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
                )
                # colour cast: linear per-channel gains, so they commute with the resampling; one
                # single-channel look-up of packed B, G, R (five times faster than a 3-channel one)
                packed = cv2.LUT(warped, self._cast_bgrx).view(np.uint8).reshape(*warped.shape, 4)
                panel = cv2.cvtColor(packed, cv2.COLOR_BGRA2BGR)
                mask = np.zeros((size[1], size[0]), dtype=np.uint8)
                cv2.fillConvexPoly(mask, fixed_point(self._ideal(panel3) - origin), 255, cv2.LINE_8, 4)
                cv2.copyTo(panel, mask, layer)
        alpha = np.zeros((size[1], size[0]), dtype=np.uint8)
        cv2.fillConvexPoly(alpha, fixed_point(bezel - origin), 255, cv2.LINE_AA, 4)
        if self._map is None:
            blend(img[y0:y1, x0:x1], layer, alpha)
            return y0, y1, x0, x1
        # lens distortion: pull the ideal layer into the raw pixels that see it
        g = self._grid_ideal
        m = self._grid_margin
        near = (g[..., 0] >= x0 - m) & (g[..., 0] <= x1 + m) & (g[..., 1] >= y0 - m) & (g[..., 1] <= y1 + m)
        if not np.any(near):
            return _NOTHING
        raw = self._grid_raw[near]
        w, h = self.intrinsics.width, self.intrinsics.height
        rx0, ry0 = (max(0, int(v) - _GRID) for v in raw.min(axis=0))
        rx1, ry1 = min(w, int(raw[:, 0].max()) + _GRID + 1), min(h, int(raw[:, 1].max()) + _GRID + 1)
        mx = self._map[0][ry0:ry1, rx0:rx1] - np.float32(x0)
        my = self._map[1][ry0:ry1, rx0:rx1] - np.float32(y0)
        border = cv2.BORDER_CONSTANT
        layer_raw = np.asarray(cv2.remap(layer, mx, my, cv2.INTER_LINEAR, borderMode=border), np.uint8)
        alpha_raw = np.asarray(cv2.remap(alpha, mx, my, cv2.INTER_LINEAR, borderMode=border), np.uint8)
        blend(img[ry0:ry1, rx0:rx1], layer_raw, alpha_raw)
        return ry0, ry1, rx0, rx1

    def _small_screen(
        self,
        screen: np.ndarray,
        scale_x: float,
        scale_y: float,
        eff: CameraEffects,
        theta: float,
        screen_id: Hashable | None,
    ) -> tuple[np.ndarray, float, float]:
        """The screen in camera grey levels at about the camera's scale, cached by ``screen_id``."""
        if screen_id is None:
            response = np.clip(np.rint(eff.response(theta)), 0, 255).astype(np.uint8)
            return downscale(screen, scale_x, scale_y, response)
        step = math.log(1.02)
        qx = math.exp(round(math.log(scale_x) / step) * step)
        qy = math.exp(round(math.log(scale_y) / step) * step)
        qt = math.radians(round(math.degrees(theta) * 2) / 2)
        key = (screen_id, qx, qy, qt, eff.black_level, eff.white_level, eff.display_gamma, eff.oblique)
        hit = self._screen_cache.get(key)
        if hit is None:
            response = np.clip(np.rint(eff.response(qt)), 0, 255).astype(np.uint8)
            hit = self._scaler(screen, qx, qy, response)
            if len(self._screen_cache) >= 4:
                self._screen_cache.pop(next(iter(self._screen_cache)))
            self._screen_cache[key] = hit
        return hit


def _describe(value: object) -> str:
    if isinstance(value, np.ndarray):
        return f"shape {value.shape}, dtype {value.dtype}"
    return type(value).__name__
