"""Conversions between ROS messages and oisac's arrays and types."""

from __future__ import annotations

import numpy as np
from sensor_msgs.msg import CameraInfo, Image

from oisac.errors import InputError
from oisac.sensing.camera import CameraIntrinsics

__all__ = ["array_to_image", "camera_info_to_intrinsics", "image_to_array", "intrinsics_to_camera_info"]

_CHANNELS = {"mono8": 1, "bgr8": 3, "rgb8": 3, "bgra8": 4, "rgba8": 4}


def image_to_array(msg: Image) -> np.ndarray:
    """A sensor_msgs/Image as an (H, W) grey or (H, W, 3/4) BGR(A) uint8 array.

    Raises:
        InputError: An encoding other than mono8, bgr8, rgb8, bgra8, rgba8, or a size mismatch.
    """
    channels = _CHANNELS.get(msg.encoding)
    if channels is None:
        raise InputError(f"unsupported image encoding {msg.encoding!r} (use one of {', '.join(_CHANNELS)})")
    row = msg.width * channels
    if msg.step < row or len(msg.data) < msg.step * msg.height:
        raise InputError(
            f"image data of {len(msg.data)} bytes does not fit {msg.width}x{msg.height} {msg.encoding}"
        )
    buf = np.frombuffer(msg.data, dtype=np.uint8, count=msg.step * msg.height).reshape(msg.height, msg.step)
    img = buf[:, :row].reshape(msg.height, msg.width, channels) if channels > 1 else buf[:, :row]
    if msg.encoding.startswith("rgb"):
        img = img[:, :, [2, 1, 0, 3][:channels]]
    return np.ascontiguousarray(img)


def array_to_image(arr: np.ndarray, encoding: str | None = None) -> Image:
    """An (H, W) grey or (H, W, 3) BGR uint8 array as a sensor_msgs/Image (header left empty)."""
    if arr.dtype != np.uint8 or arr.ndim not in (2, 3):
        raise InputError(f"image must be a 2-D or 3-D uint8 array, got {arr.dtype} {arr.shape}")
    msg = Image()
    msg.height, msg.width = int(arr.shape[0]), int(arr.shape[1])
    msg.encoding = encoding or ("mono8" if arr.ndim == 2 else "bgr8")
    msg.is_bigendian = 0
    msg.step = (
        int(arr.strides[0])
        if arr.flags["C_CONTIGUOUS"]
        else msg.width * (1 if arr.ndim == 2 else arr.shape[2])
    )
    msg.data = np.ascontiguousarray(arr).tobytes()
    return msg


def camera_info_to_intrinsics(msg: CameraInfo) -> CameraIntrinsics:
    """A sensor_msgs/CameraInfo as :class:`CameraIntrinsics` (K and D; plumb_bob, rational, equidistant)."""
    k = list(msg.K)
    model = msg.distortion_model or "plumb_bob"
    return CameraIntrinsics(
        width=int(msg.width),
        height=int(msg.height),
        fx=float(k[0]),
        fy=float(k[4]),
        cx=float(k[2]),
        cy=float(k[5]),
        dist=tuple(float(d) for d in msg.D),
        distortion_model=model,
    )


def intrinsics_to_camera_info(intr: CameraIntrinsics) -> CameraInfo:
    """:class:`CameraIntrinsics` as a sensor_msgs/CameraInfo (identity rectification)."""
    msg = CameraInfo()
    msg.width, msg.height = intr.width, intr.height
    msg.distortion_model = intr.distortion_model
    msg.D = list(intr.dist)
    msg.K = [intr.fx, 0.0, intr.cx, 0.0, intr.fy, intr.cy, 0.0, 0.0, 1.0]
    msg.R = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    msg.P = [intr.fx, 0.0, intr.cx, 0.0, 0.0, intr.fy, intr.cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    return msg
