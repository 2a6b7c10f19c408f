"""Camera frames with the receiver's detections drawn (for videos and logs)."""

from __future__ import annotations

import cv2
import numpy as np

from oisac.link.results import RxResult

__all__ = ["annotate", "encode_jpeg"]

_RED = (0, 0, 255)
_GREEN = (0, 255, 0)


def annotate(t: float, image: np.ndarray, result: RxResult) -> np.ndarray:
    """A copy of the BGR (or grey) ``image`` with the marker points A-D and the status line drawn.

    Args:
        t: Exposure time, seconds (shown in the status line).
        image: The camera frame.
        result: What the receiver got from it.
    """
    out = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image.copy()
    if result.points is not None:
        for (u, v), name in zip(result.points, "ABCD", strict=True):
            cv2.circle(out, (round(u), round(v)), 4, _RED, 1, cv2.LINE_AA)
            cv2.putText(out, name, (round(u) + 5, round(v) - 5), cv2.FONT_HERSHEY_SIMPLEX, 0.4, _RED, 1)
    label = f"t={t:5.2f}s {result.status}"
    if result.packet is not None:
        label += f" v={result.packet.v:+.3f} w={result.packet.omega:+.3f}"
    cv2.putText(out, label, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, _GREEN, 1)
    return out


def encode_jpeg(image: np.ndarray, quality: int = 80) -> bytes:
    """``image`` as JPEG bytes.

    Raises:
        ValueError: OpenCV cannot encode it.
    """
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise ValueError(f"cannot JPEG-encode an image of shape {image.shape}")
    return bytes(buf.tobytes())
