"""``oisac tx`` and ``oisac rx``: the link on a real screen and a real camera, without ROS."""

from __future__ import annotations

import json
import os
import socket
import stat
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any, TextIO

import cv2
import numpy as np

from oisac.cli.checks import bounded_lines, check_int
from oisac.errors import InputError, OisacError
from oisac.files import MAX_IMAGE_PIXELS, MAX_IMAGE_SIDE, image_size, read_head
from oisac.link.auth import LinkKey
from oisac.link.layout import ScreenLayout
from oisac.link.packet import SEQ_MODULUS, Mode, Packet, VelocityLimits
from oisac.link.receiver import Receiver
from oisac.link.transmitter import FrameRenderer
from oisac.sensing.camera import CameraIntrinsics, load_camera_info
from oisac.sensing.geometry import Mount
from oisac.sensing.pose import estimate_pose

__all__ = ["MAX_CAMERA_INDEX", "parse_velocity", "rx", "tx"]

#: Largest camera index accepted by ``oisac rx --camera N``.
MAX_CAMERA_INDEX = 255


def parse_velocity(line: str) -> tuple[float, float]:
    """``"v omega"`` or ``{"v": .., "omega": ..}`` as floats (m/s, rad/s).

    Raises:
        InputError: Anything else.
    """
    text = line.strip()
    try:
        if text.startswith("{"):
            data = json.loads(text)
            return float(data["v"]), float(data["omega"])
        v, omega = text.split()
        return float(v), float(omega)
    except (ValueError, KeyError, TypeError, json.JSONDecodeError):
        raise InputError(f'expected \'v omega\' or {{"v": .., "omega": ..}}, got {text!r}') from None


def _bind(udp_port: int | None) -> socket.socket | None:
    """The UDP socket on 127.0.0.1:``udp_port`` (None: read stdin).

    Raises:
        InputError: The port is out of range or cannot be bound.
    """
    if udp_port is None:
        return None
    check_int(udp_port, "--udp", 1, 65535)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind(("127.0.0.1", udp_port))
    except OSError as err:
        sock.close()
        raise InputError(f"--udp {udp_port}: cannot listen on 127.0.0.1:{udp_port}: {err.strerror}") from None
    return sock


def _lines(sock: socket.socket | None) -> Iterator[str]:
    if sock is None:
        yield from bounded_lines(sys.stdin)
        return
    with sock:
        while True:
            data, _ = sock.recvfrom(4096)
            yield data.decode("utf-8", "replace")


def _window(windowed: bool) -> Any:
    """The full-screen window, or a one-line error when there is no display to show it on.

    Raises:
        OisacError: No display (``$DISPLAY`` unset on X11 systems), or Tk cannot open it.
    """
    if sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
        raise OisacError("tx needs a display: $DISPLAY is not set (run it on the leader's screen)")
    try:
        import tkinter

        from oisac.ros.window import FullScreenWindow
    except ImportError as err:
        raise OisacError(f"tx needs Tk and Pillow: {err}") from None
    try:
        window = FullScreenWindow("oisac tx")
        if windowed:
            window.root.attributes("-fullscreen", False)
    except tkinter.TclError as err:
        raise OisacError(f"tx cannot open a window: {err}") from None
    return window


def tx(
    mode: str,
    udp_port: int | None = None,
    windowed: bool = False,
    key: LinkKey | None = None,
    layout: ScreenLayout | None = None,
) -> int:
    """Show frames in a full-screen window for velocities read from stdin or a local UDP port.

    Each line (or datagram) is ``v omega`` or a JSON object; bad lines are reported on stderr
    and skipped. Ends at end of input (stdin) or when the window is closed. With ``key``,
    frames are authenticated with clock counters (this machine's clock, in milliseconds).
    ``layout``: the screen layout (None: the mode's built-in one); its id goes to stderr.

    Returns:
        0.
    """
    renderer = FrameRenderer(layout, mode=mode, key=key, clock=time.time)
    limits = VelocityLimits()
    sock = _bind(udp_port)
    try:
        window = _window(windowed)
    except OisacError:
        if sock is not None:
            sock.close()
        raise
    print(f"oisac tx: layout id {renderer.layout.layout_id}", file=sys.stderr)
    done = threading.Event()

    def feed() -> None:
        seq = 0
        for line in _lines(sock):
            if not line.strip():
                continue
            try:
                v, omega = parse_velocity(line)
                packet = Packet(
                    float(np.clip(v, -limits.v_max, limits.v_max)),
                    float(np.clip(omega, -limits.omega_max, limits.omega_max)),
                    seq % SEQ_MODULUS if renderer.mode is Mode.DEFAULT else None,
                )
                window.show(renderer.render(packet))
                seq += 1
            except OisacError as err:
                print(f"oisac tx: skipped: {err}", file=sys.stderr)
        done.set()

    # the blank frame first: queued after the thread starts, it could replace the first packet's
    # frame (already queued by a fast feed) and stay on the screen
    window.show(renderer.static_frame)
    threading.Thread(target=feed, daemon=True).start()
    window.run_until(lambda: done.is_set() and window.shown > 0)
    return 0


def _check_size(width: float, height: float, source: str) -> None:
    if width * height > MAX_IMAGE_PIXELS or max(width, height) > MAX_IMAGE_SIDE:
        raise InputError(
            f"--camera {source!r}: frames of {width:.0f}x{height:.0f} pixels are too large "
            f"(the limit is {MAX_IMAGE_PIXELS} pixels, e.g. 4096x4096)"
        )


def _open_source(source: str) -> cv2.VideoCapture:
    """Open a camera (an index) or a video file (or a stream URL, or an image-sequence pattern).

    Raises:
        InputError: An index out of range; a path that does not exist or is a folder, a pipe
            or a socket; a source whose frames are over the pixel limit.
        OisacError: OpenCV cannot open it.
    """
    if source.isascii() and source.isdigit():
        cap = cv2.VideoCapture(check_int(int(source), "--camera (a camera index)", 0, MAX_CAMERA_INDEX))
    else:
        if "://" not in source and "%" not in source:  # a file: not a URL, not a pattern (img%03d.png)
            try:
                mode = os.stat(source).st_mode
            except OSError as err:
                raise InputError(f"cannot open camera or video {source!r}: {err.strerror or err}") from None
            if not (stat.S_ISREG(mode) or stat.S_ISCHR(mode)):  # a file, or a device (/dev/video0)
                raise InputError(f"cannot open camera or video {source!r}: not a file or a camera device")
            found = image_size(read_head(source))  # a still image: its header says its size
            if found is not None and found[1] is not None:
                _check_size(*found[1], source)
        cap = cv2.VideoCapture(source)
    if not cap.isOpened():
        raise OisacError(f"cannot open camera or video {source!r}")
    try:
        _check_size(cap.get(cv2.CAP_PROP_FRAME_WIDTH), cap.get(cv2.CAP_PROP_FRAME_HEIGHT), source)
    except InputError:
        cap.release()
        raise
    return cap


def rx(
    source: str,
    mode: str,
    camera: Path | None,
    max_frames: int | None = None,
    out: TextIO | None = None,
    key: LinkKey | None = None,
    layout: ScreenLayout | None = None,
) -> int:
    """Decode a live camera (an index) or a video file; one JSON line per frame.

    With ``key``, only authenticated frames with a fresh clock counter are accepted, so this
    machine's clock must be synchronised with the transmitter's. ``layout``: the screen layout
    (None: the mode's built-in one); in default mode frames of another layout are refused. Each
    line gives its ``layout_id``.

    Returns:
        0, or 2 if the source cannot be opened.
    """
    out = out or sys.stdout
    if max_frames is not None:
        check_int(max_frames, "--frames", 0)
    intr = load_camera_info(camera) if camera is not None else None
    cap = _open_source(source)
    receiver = Receiver(layout, mode=mode, intrinsics=intr, key=key, clock=time.time)
    cam = intr or CameraIntrinsics.default()
    paper = receiver.mode is Mode.PAPER
    k = 0
    try:
        while max_frames is None or k < max_frames:
            ok, frame = cap.read()
            if not ok:
                break
            _check_size(frame.shape[1], frame.shape[0], source)
            if intr is None and (frame.shape[1], frame.shape[0]) != (cam.width, cam.height):
                # no calibration given: assume SPEC's field of view scaled to this image
                f = 500.0 * frame.shape[1] / 640
                cam = CameraIntrinsics(
                    frame.shape[1], frame.shape[0], f, f, frame.shape[1] / 2, frame.shape[0] / 2
                )
            result = receiver.receive(frame)
            pose = None
            if result.points is not None:
                est = estimate_pose(
                    cam.undistort_points(result.points),
                    cam,
                    receiver.layout,
                    Mount(),
                    method="paper" if paper else "planar",
                )
                pose = None if est is None else {"x": est.pose.x, "y": est.pose.y, "gamma": est.pose.gamma}
            record = {
                "frame": k,
                "layout_id": receiver.layout.layout_id,
                "status": result.status,
                "points": None if result.points is None else np.round(result.points, 3).tolist(),
                "pose": pose,
                "packet": None if result.packet is None else result.packet.as_json(),
                "timings_ms": {name: round(v * 1e3, 3) for name, v in result.timings.items()},
            }
            print(json.dumps(record), file=out, flush=True)
            k += 1
    finally:
        cap.release()
    if k == 0 and max_frames != 0:
        raise OisacError(f"no frame could be read from {source!r} (not a video, or an empty one)")
    return 0
