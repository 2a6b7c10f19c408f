"""The sweep engine on a real Dask cluster: ``dask scheduler`` and ``dask worker`` as processes here.

The results must equal a run in this process exactly; a worker killed mid-sweep loses no point;
an interrupted client resumes to the same table.
"""

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import asdict
from pathlib import Path

import pytest

from oisac.experiments import ekf_tuning as et
from oisac.experiments import formation as fm
from oisac.experiments.link_bench import run_link_bench
from oisac.experiments.sweep import ResultStore, Sweep

SRC = Path(__file__).resolve().parents[1] / "src"
BENCH = {"frames": 3, "distances": [0.8, 2.4], "angles": [50], "seed": 11}  # 6 points
WAIT_S = 60.0  # bound on every wait for a process


def _env() -> dict[str, str]:
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join(filter(None, [str(SRC), os.environ.get("PYTHONPATH")])),
    }
    env.pop("DASK_SCHEDULER_ADDRESS", None)
    return env


def _spawn(args: list[str], log: Path) -> subprocess.Popen[bytes]:
    with log.open("ab") as fh:
        return subprocess.Popen(
            [sys.executable, "-m", *args],
            env=_env(),
            stdout=fh,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            # Ctrl-C as a terminal gives it, even when the suite itself was started in the
            # background, where the shell hands down SIGINT ignored
            preexec_fn=_default_sigint,
        )


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _stop(procs: list[subprocess.Popen[bytes]]) -> None:
    for p in procs:
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(timeout=5)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(timeout=10)


def _wait(condition, what: str, procs=()) -> None:
    end = time.monotonic() + WAIT_S
    while not condition():
        dead = [p.args for p in procs if p.poll() is not None]
        if dead or time.monotonic() > end:
            raise RuntimeError(f"{what}: not within {WAIT_S:.0f} s (exited: {dead})")
        time.sleep(0.1)


def _workers(address: str) -> int:
    from distributed import Client

    with Client(address, timeout=10, set_as_default=False) as c:
        return len(c.scheduler_info()["workers"])


class Cluster:
    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.log = tmp / "dask.log"
        file = tmp / "scheduler.json"
        args = ["dask", "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard"]
        self.procs = [_spawn([*args, "--scheduler-file", str(file)], self.log)]
        _wait(lambda: file.exists() and "address" in file.read_text(), "scheduler file", self.procs)
        self.address: str = json.loads(file.read_text())["address"]

    def add_workers(self, count: int) -> list[subprocess.Popen[bytes]]:
        n = len(self.procs) - 1
        args = ["dask", "worker", self.address, "--nthreads", "1", "--no-nanny", "--no-dashboard"]
        new = [_spawn([*args, "--host", "127.0.0.1", "--name", f"w{n + k}"], self.log) for k in range(count)]
        self.procs += new
        _wait(lambda: _workers(self.address) >= n + count, f"{count} more workers", [self.procs[0], *new])
        return new


@pytest.fixture(scope="module")
def cluster(tmp_path_factory) -> Iterator[Cluster]:
    c = None
    try:
        c = Cluster(tmp_path_factory.mktemp("dask"))
        c.add_workers(2)
        yield c
    finally:
        if c is not None:
            _stop(c.procs[1:] + c.procs[:1])  # the workers, then the scheduler


@pytest.fixture(scope="module")
def local_bench() -> list[dict]:
    return [asdict(p) for p in run_link_bench(**BENCH)]  # in this process


def _same(points) -> list[dict]:
    return json.loads(json.dumps([asdict(p) for p in points]))


def test_the_link_bench_on_a_cluster_equals_the_local_run_exactly(cluster, local_bench):
    with Sweep.from_args(1, cluster.address) as engine:
        assert engine.kind == "cluster" and "2 workers" in engine.describe()
        remote = run_link_bench(**BENCH, workers=engine)
    assert _same(remote) == json.loads(json.dumps(local_bench))
    assert engine.computed == 6


def test_the_braking_sweep_on_a_cluster_equals_the_local_run_exactly(cluster, monkeypatch):
    ekf = et.tuned_ekf()
    local = fm.braking_sweep(ekf, levels=(0.3,), trials=1)
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", cluster.address)  # the engine finds it there too
    with Sweep.from_args(1) as engine:
        remote = fm.braking_sweep(ekf, levels=(0.3,), trials=1, workers=engine)
    assert remote == local
    assert [r["follower"] for r in remote] == ["oisac", "oisac_unplanned", "oisac_command", "paper", "ekf"]


def test_a_local_cluster_gives_the_same_points(local_bench):
    with Sweep(2) as engine:
        assert engine.kind == "local"
        points = run_link_bench(**BENCH, workers=engine)
    assert _same(points) == json.loads(json.dumps(local_bench))


def test_a_worker_killed_mid_sweep_loses_no_point(cluster, local_bench):
    (doomed,) = cluster.add_workers(1)  # a third worker, killed at the first finished point
    finished: list[int] = []

    def kill_at_first(_frames: int) -> None:
        finished.append(1)
        if len(finished) == 1:
            os.kill(doomed.pid, signal.SIGKILL)

    with Sweep.from_args(1, cluster.address) as engine:
        points = run_link_bench(**BENCH, workers=engine, progress=kill_at_first)
    doomed.wait(timeout=10)
    assert doomed.returncode == -signal.SIGKILL
    assert _same(points) == json.loads(json.dumps(local_bench))  # every point, each exactly once
    assert len(finished) == 6


def test_an_interrupted_client_resumes_to_the_same_table(cluster, local_bench, tmp_path):
    out = tmp_path / "out"
    args = ["oisac.cli.main", "link-bench", "--frames", str(BENCH["frames"]), "--seed", str(BENCH["seed"])]
    args += ["--distances", *map(str, BENCH["distances"]), "--angles", *map(str, BENCH["angles"])]
    args += ["--out", str(out), "--scheduler", cluster.address]
    client = _spawn(args, tmp_path / "client.log")
    try:
        store = out / "sweep-store" / "link-bench"
        _wait(lambda: store.is_dir() and len(ResultStore(store, resume=True)) >= 1, "first point", [client])
        client.send_signal(signal.SIGINT)  # Ctrl-C
        assert client.wait(timeout=WAIT_S) == 130
    finally:
        _stop([client])
    log = (tmp_path / "client.log").read_text()
    assert "interrupted;" in log and "Traceback" not in log
    kept = len(ResultStore(store, resume=True))
    assert kept >= 1
    resumed = ResultStore(store, resume=True)
    with Sweep.from_args(1, cluster.address) as engine:
        points = run_link_bench(**BENCH, workers=engine, store=resumed)
    assert _same(points) == json.loads(json.dumps(local_bench))
    assert resumed.loaded == kept and engine.computed == 6 - kept  # only what was left ran


def test_ctrl_c_of_a_local_cluster_run_stops_quietly_and_keeps_the_finished_points(tmp_path):
    out = tmp_path / "out"
    args = ["oisac.cli.main", "link-bench", "--frames", "2", "--workers", "2", "--out", str(out)]
    client = _spawn(args, tmp_path / "client.log")  # its own process group, as a terminal's job
    try:
        store = out / "sweep-store" / "link-bench"
        _wait(lambda: store.is_dir() and len(ResultStore(store, resume=True)) >= 1, "first point", [client])
        with contextlib.suppress(ProcessLookupError):
            os.killpg(client.pid, signal.SIGINT)  # the terminal sends it to every process of the job
        assert client.wait(timeout=WAIT_S) == 130
    finally:
        _stop([client])
    log = (tmp_path / "client.log").read_text()
    assert "interrupted;" in log and "Traceback" not in log, log[-2000:]
    assert len(ResultStore(store, resume=True)) >= 1


def test_an_interrupted_run_leaves_dasks_loggers_silent_through_the_teardown():
    """Ctrl-C mid-gather: what Dask logs while the client goes down must not reach the user."""
    import logging
    import math

    from oisac.experiments.sweep import Task

    names = ("distributed", "tornado", "asyncio")
    before = {n: logging.getLogger(n).level for n in names}

    def ctrl_c(_index: int, _value: object) -> None:
        raise KeyboardInterrupt

    try:
        with Sweep(2) as engine:
            assert engine.kind == "local"
            with pytest.raises(KeyboardInterrupt):
                engine.run([Task(f"sqrt {k}", math.sqrt, (float(k),)) for k in range(4)], on_result=ctrl_c)
        # (an engine that was not interrupted gives the levels back when it closes)
        assert {n: logging.getLogger(n).level for n in names} == dict.fromkeys(names, logging.CRITICAL)
    finally:
        for n, level in before.items():
            logging.getLogger(n).setLevel(level)
