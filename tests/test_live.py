"""``oisac tx`` in a real window under Xvfb, and ``oisac rx`` on a video file."""

from __future__ import annotations

import io
import json
import math
import os
import shutil
import subprocess
import sys
import time

import cv2
import numpy as np
import pytest

from oisac.cli.live import parse_velocity, rx
from oisac.cli.main import main
from oisac.errors import InputError, OisacError
from oisac.link.receiver import Receiver
from oisac.sensing.geometry import RelativePose
from oisac.sim.camera_model import CameraEffects, CameraModel

STRAIGHT = """
name = "t"
duration = 1.0
s0 = [1.0, 0.0, 0.0]
[[segment]]
duration = 1.0
v = 0.2
omega = 0.0
s_bar = [1.0, 0.0, 0.0]
"""


def test_parse_velocity():
    assert parse_velocity("0.3 -0.1\n") == (0.3, -0.1)
    assert parse_velocity('{"v": 0.1, "omega": 0.05}') == (0.1, 0.05)
    for bad in ("0.3", "a b", '{"v": 1}', "1 2 3"):
        with pytest.raises(InputError):
            parse_velocity(bad)


def test_rx_decodes_a_video_file(tmp_path):
    scen = tmp_path / "s.toml"
    scen.write_text(STRAIGHT)
    video = tmp_path / "cam.mp4"
    assert main(["run", str(scen), "--out", str(tmp_path), "--video", str(video)]) == 0
    out = io.StringIO()
    assert rx(str(video), "default", None, out=out) == 0
    lines = [json.loads(line) for line in out.getvalue().splitlines()]
    assert len(lines) == 31
    ok = [rec for rec in lines if rec["status"] == "ok"]
    assert len(ok) >= 28  # mp4v compression on top of the camera model
    speeds = [rec["packet"]["v"] for rec in ok]
    # the leader accelerates from rest at 0.5 m/s^2 to 0.2 m/s; the screen shows it with a delay
    assert all(-1e-9 <= v <= 0.2 + 1e-9 for v in speeds) and speeds == sorted(speeds)
    assert speeds[-1] > 0.15
    for rec in ok:
        assert abs(rec["pose"]["x"] - 1.0) < 0.15
    with pytest.raises(Exception, match="cannot open"):
        rx(str(tmp_path / "missing.mp4"), "default", None)


def test_rx_on_a_video_without_frames_is_an_error(tmp_path):
    empty = tmp_path / "empty.avi"
    cv2.VideoWriter(str(empty), cv2.VideoWriter_fourcc(*"MJPG"), 30, (640, 480)).release()
    assert cv2.VideoCapture(str(empty)).isOpened()  # it opens, and holds no frame
    out = io.StringIO()
    with pytest.raises(OisacError, match="no frame could be read"):
        rx(str(empty), "default", None, out=out)
    assert out.getvalue() == ""


def test_rx_with_a_key_accepts_only_the_leaders_clock_counter_frames(tmp_path):
    import cv2

    from oisac.link.auth import LinkKey
    from oisac.link.packet import Packet
    from oisac.link.transmitter import FrameRenderer

    key = LinkKey(bytes(range(16)))
    tx = FrameRenderer(key=key, clock=time.time)  # what `oisac tx --key-file` shows
    cam = CameraModel(np.random.default_rng(4), layout=tx.layout)
    video = tmp_path / "keyed.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 16, (640, 480))
    pose = RelativePose.from_screen_distance(1.0, 0.2)
    for k in range(6):
        writer.write(cam.capture(tx.render(Packet(0.05 * k, 0.0)), pose, CameraEffects()).image)
        time.sleep(0.002)
    writer.release()
    results = {}
    for name, k in (("leader", key), ("other", LinkKey(bytes(range(1, 17)))), ("none", None)):
        out = io.StringIO()
        assert rx(str(video), "default", None, out=out, key=k) == 0
        results[name] = [json.loads(line)["status"] for line in out.getvalue().splitlines()]
    assert results["leader"].count("ok") >= 5
    assert results["other"] == results["none"] == ["bad_packet"] * 6


def _need(tool: str) -> None:
    if shutil.which(tool) is None:
        if os.environ.get("OISAC_REQUIRE_ROS") == "1":
            pytest.fail(f"{tool} is required in CI")
        pytest.skip(f"{tool} not installed")


def test_tx_draws_into_a_real_window_and_the_capture_decodes():
    _need("Xvfb")
    pytest.importorskip("tkinter")
    from PIL import ImageGrab

    display = f":{90 + os.getpid() % 9}"
    xvfb = subprocess.Popen(["Xvfb", display, "-screen", "0", "1920x1080x24", "-nolisten", "tcp"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    env = dict(os.environ, DISPLAY=display)
    try:
        time.sleep(1.5)
        proc = subprocess.Popen(
            [sys.executable, "-m", "oisac.cli.main", "tx"], stdin=subprocess.PIPE, env=env
        )
        assert proc.stdin is not None
        proc.stdin.write(b"0.3 -0.1\n")
        proc.stdin.flush()
        # grab the screen until the window shows the packet (a loaded machine draws it late)
        deadline = time.monotonic() + 30.0
        while True:
            time.sleep(1.0)
            shot = np.asarray(ImageGrab.grab(xdisplay=display).convert("L"))
            # what the panel showed, seen by the camera model at 1 m and 20 degrees
            frame = CameraModel(np.random.default_rng(0)).capture(
                np.ascontiguousarray(shot),
                RelativePose.from_screen_distance(1.0, math.radians(20)),
                CameraEffects(),
            )
            result = Receiver().receive(frame.image)
            if result.status == "ok" or time.monotonic() > deadline:
                break
        proc.stdin.close()
        assert proc.wait(timeout=20) == 0
    finally:
        xvfb.terminate()
        xvfb.wait(timeout=10)
    assert shot.shape == (1080, 1920)
    assert result.status == "ok" and result.packet is not None
    assert (
        abs(result.packet.v - 0.3) < 0.6 / 1023 + 1e-9 and abs(result.packet.omega + 0.1) < 0.2 / 1023 + 1e-9
    )
    assert np.abs(result.points - frame.points).max() < 0.5
