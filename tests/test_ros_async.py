"""The follower node's control loop never waits for vision, over a real ROS master.

A follower node whose receiver takes 2 s per decode (``tests/ros_slow_follower.py``) is fed a
rendered leader screen at 30 Hz: it must still publish its command at 10 Hz, and a stop, since
every frame it decodes is too old to use. With the real receiver the same feed is decoded and
followed. Without rospy these tests are skipped, unless OISAC_REQUIRE_ROS=1 (as in CI).
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

if os.environ.get("OISAC_REQUIRE_ROS") == "1":
    import rospy  # noqa: F401 - a missing ROS fails here instead of skipping
pytest.importorskip("rospy")

from oisac.control.follower import Follower
from oisac.ros.decode_worker import LatestWorker

HERE = Path(__file__).parent
SLOW_FOLLOWER, PROBE = HERE / "ros_slow_follower.py", HERE / "ros_async_probe.py"
Start = Callable[..., "subprocess.Popen[bytes]"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="module")
def ros_start(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[dict[str, str], Start]]:
    """A private rosmaster, its environment, and ``start(argv, name, **params)`` to start a node.

    This process makes no rospy node of its own (rospy allows one per process, never restarted,
    and tests/test_ros.py makes one): tests/ros_async_probe.py does the measuring.
    """
    logs = tmp_path_factory.mktemp("ros_async")
    port = _free_port()
    env = dict(
        os.environ,
        ROS_MASTER_URI=f"http://127.0.0.1:{port}",
        ROS_IP="127.0.0.1",
        ROS_HOME=str(logs),
    )
    env.pop("ROS_HOSTNAME", None)
    master = subprocess.Popen(
        ["rosmaster", "--core", "-p", str(port)],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    import rosgraph

    deadline = time.monotonic() + 20
    while not rosgraph.Master("/probe", master_uri=env["ROS_MASTER_URI"]).is_online():
        if time.monotonic() > deadline:
            master.kill()
            pytest.fail("rosmaster did not come up")
        time.sleep(0.2)
    procs: list[subprocess.Popen[bytes]] = []

    def start(argv: list[str], name: str, **params: object) -> subprocess.Popen[bytes]:
        args = [sys.executable, *argv, f"__name:={name}"] + [f"_{k}:={v}" for k, v in params.items()]
        # stderr to a file: a pipe nobody reads could fill and stall the node being timed
        with (logs / f"{name}.stderr").open("wb") as err:
            p = subprocess.Popen(args, env=env, stdout=subprocess.DEVNULL, stderr=err)
        procs.append(p)
        return p

    yield env, start
    for p in procs:
        p.terminate()
    for p in procs:
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()
    master.terminate()
    master.wait(timeout=10)


def _probe(env: dict[str, str], ns: str, node: str, window: float) -> dict[str, Any]:
    """Run tests/ros_async_probe.py against the node: what it sent, and the commands it measured."""
    out = subprocess.run(
        [sys.executable, str(PROBE), ns, node, str(window)],
        env=env,
        capture_output=True,
        text=True,
        timeout=window + 120,
    )
    lines = out.stdout.strip().splitlines()
    assert lines, out.stderr
    result: dict[str, Any] = json.loads(lines[-1])
    assert out.returncode == 0 and result["error"] is None, (result["error"], out.stderr)
    return result


def _rate(window: list[list[float]]) -> tuple[float, float]:
    """Mean rate (Hz) of commands from their receipt times, first to last, and the longest gap (s)."""
    assert len(window) >= 2
    times = np.array([c[0] for c in window])
    return (len(times) - 1) / float(times[-1] - times[0]), float(np.diff(times).max())


@pytest.mark.parametrize("wait", ["sleep", "busy"])
def test_follower_publishes_on_time_and_stops_while_each_decode_takes_2_s(ros_start, wait):
    """Issue 13: 10 Hz ± 10% while a 2 s decode is forced; every frame comes too late: a stop."""
    env, start = ros_start
    ns, node = f"/slow_{wait}", f"slow_follower_{wait}"
    start(
        [str(SLOW_FOLLOWER), "2.0", wait],
        node,
        image_topic=f"{ns}/image_raw",
        camera_info_topic=f"{ns}/camera_info",
        cmd_topic=f"{ns}/cmd_vel",
        s_bar="[0.75,0.0,0.0]",
    )
    got = _probe(env, ns, node, 6.0)  # three forced decodes, at least
    rate, gap = _rate(got["window"])
    print(f"{wait}: {rate:.3f} Hz over {len(got['window'])} commands, longest gap {gap * 1e3:.0f} ms")
    assert got["sent"] > 200
    assert 9.0 <= rate <= 11.0
    # the leader is 0.25 m too far and driving: a fresh frame would drive the follower on
    assert all(v == 0.0 and w == 0.0 for _, v, w in got["cmds"])
    diags = got["diags"]
    decoded = [d for d in diags if d["decode_ms_max"] is not None]
    assert decoded and min(d["decode_ms_max"] for d in decoded) >= 1900.0
    assert sum(d["late"] for d in diags) >= 3 and sum(d["frames"] for d in diags) >= 3
    assert sum(d["dropped"] for d in diags) > 100  # 30 Hz in, 0.5 Hz decoded
    assert any(d["decoding_s"] is not None for d in diags)
    assert all(d["decoder_alive"] for d in diags)
    ages = [d["frame_age_s"] for d in diags if d["frame_age_s"] is not None]
    assert ages and max(ages) >= 2.0  # the newest decoded image is always over 2 s old


def test_follower_with_the_real_receiver_decodes_and_follows(ros_start):
    env, start = ros_start
    ns, node = "/fast", "fast_follower"
    start(
        ["-m", "oisac.ros.follower_node"],
        node,
        image_topic=f"{ns}/image_raw",
        camera_info_topic=f"{ns}/camera_info",
        cmd_topic=f"{ns}/cmd_vel",
        s_bar="[0.75,0.0,0.0]",
    )
    got = _probe(env, ns, node, 4.0)
    rate, _ = _rate(got["window"])
    assert 9.0 <= rate <= 11.0
    assert max(v for _, v, _ in got["window"]) > 0.1  # the leader is ahead and driving: it follows
    reports = [d for d in got["diags"] if d["frames"]]
    assert reports and max(d["packet_rate"] for d in reports) > 0.9
    assert sum(d["late"] for d in reports) == 0
    assert max(d["decode_ms_max"] for d in reports) < 500.0
    if callable(getattr(Follower, "diagnostics", None)):  # the Follower's own, merged in
        assert all(isinstance(d.get("follower"), dict) for d in reports)


def test_latest_worker_keeps_the_newest_item_and_stops():
    gate = threading.Event()
    seen: list[int] = []

    def handle(item: int) -> None:
        gate.wait(timeout=10)
        seen.append(item)

    worker: LatestWorker[int] = LatestWorker(handle, name="test-worker")
    worker.start()
    worker.submit(0)
    deadline = time.monotonic() + 10
    while worker.take_stats().running_s is None:  # 0 is being handled
        assert time.monotonic() < deadline
        time.sleep(0.01)
    for i in range(1, 6):
        worker.submit(i)  # 1..4 replaced before the worker is free
    gate.set()
    while len(seen) < 2:
        assert time.monotonic() < deadline
        time.sleep(0.01)
    stats = worker.take_stats()
    assert seen == [0, 5] and stats.dropped == 4 and stats.handled == 2
    assert stats.busy_ms_max is not None and stats.running_s is None
    worker.stop(timeout=5)
    assert not worker.alive
    worker.submit(6)  # after stop: kept nowhere, handled never
    time.sleep(0.1)
    assert seen == [0, 5]
