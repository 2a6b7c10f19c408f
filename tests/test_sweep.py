"""The sweep engine in this process: the result store, resuming, argument checks, trial statistics."""

import math
import socket

import pytest

from oisac.cli.main import main
from oisac.errors import InputError
from oisac.experiments import trials as tr
from oisac.experiments.report_io import trials_section
from oisac.experiments.sweep import ResultStore, Sweep, Task, check_scheduler_address, task_key
from oisac.experiments.sweep_workers import noop


def _square(x: int) -> int:
    return x * x


def _tasks(n: int) -> list[Task]:
    return [Task(task_key(_square, i), _square, (i,), cost=float(i % 3)) for i in range(n)]


def test_results_come_back_in_task_order_and_equal_keys_run_once():
    engine = Sweep(1)
    tasks = [*_tasks(5), Task(task_key(_square, 3), _square, (3,))]
    seen: list[int] = []
    assert engine.run(tasks, on_result=lambda i, v: seen.append(i)) == [0, 1, 4, 9, 16, 9]
    assert sorted(seen) == list(range(6))
    assert engine.computed == 5


def test_a_store_keeps_every_finished_task_and_a_resumed_sweep_runs_only_the_rest(tmp_path):
    store = ResultStore(tmp_path / "store")
    engine = Sweep(1)

    def stop_after_three(i: int, _v: object) -> None:
        if i == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        engine.run(_tasks(8), store, stop_after_three)
    assert len(store) == 3  # what finished before the interrupt is on disk
    again = Sweep(1)
    resumed = ResultStore(tmp_path / "store", resume=True)
    assert again.run(_tasks(8), resumed) == [i * i for i in range(8)]
    assert again.computed == 5 and resumed.loaded == 3
    fresh = ResultStore(tmp_path / "store")  # not resuming: the old records go
    assert len(fresh) == 0


def test_an_unreadable_or_foreign_record_is_run_again(tmp_path):
    store = ResultStore(tmp_path)
    key = task_key(_square, 4)
    store.save(key, 16)
    assert store.load(key) == (True, 16)
    store.path(key).write_bytes(b"\x80\x05not a pickle")
    assert store.load(key) == (False, None)
    other = task_key(_square, 5)
    store.path(other).write_bytes(store.path(key).read_bytes())
    store.save(key, 16)
    store.path(other).write_bytes(store.path(key).read_bytes())  # a record under the wrong name
    assert store.load(other) == (False, None)
    assert not list(tmp_path.glob("*.tmp"))  # atomic writes leave no temporary file


def test_task_keys_hold_what_the_result_depends_on_and_refuse_addresses():
    assert task_key(_square, 2) != task_key(_square, 3)
    assert task_key(_square, 2) != task_key(noop, 2)
    with pytest.raises(TypeError):
        task_key(_square, object())


@pytest.mark.parametrize(
    "address", ["tcp://127.0.0.1:8786", "tcp://scheduler.lab:1", "tcp://[::1]:8786", " tcp://h:65535 "]
)
def test_scheduler_addresses_of_the_right_form_pass(address):
    host, port = check_scheduler_address(address)
    assert host and 1 <= port <= 65535


@pytest.mark.parametrize(
    "address",
    [
        "127.0.0.1:8786",
        "http://h:8786",
        "tcp://h",
        "tcp://h:0",
        "tcp://h:99999",
        "tcp://:8786",
        "tcp://h:1/x",
    ],
)
def test_malformed_scheduler_addresses_are_refused(address):
    with pytest.raises(InputError, match="scheduler"):
        check_scheduler_address(address)
    with pytest.raises(InputError):
        Sweep(2, address)


@pytest.mark.parametrize("workers", [0, -1, 1025, True, 2.0])
def test_bad_worker_counts_are_refused(workers):
    with pytest.raises(InputError, match="workers"):
        Sweep(workers)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_an_unreachable_scheduler_is_one_line_before_anything_runs(tmp_path, capsys, monkeypatch):
    address = f"tcp://127.0.0.1:{_free_port()}"
    code = main(["link-bench", "--frames", "1", "--out", str(tmp_path / "o"), "--scheduler", address])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and "cannot connect" in err and address in err
    assert not (tmp_path / "o" / "sweep-store").exists()  # nothing measured, nothing cleared
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", "not-an-address")
    assert main(["experiments", "--quick", "--out", str(tmp_path / "e")]) == 2
    assert "tcp://HOST:PORT" in capsys.readouterr().err


@pytest.mark.parametrize("trials", ["1", "0", "-3"])
def test_trials_below_two_are_refused(tmp_path, capsys, trials):
    assert main(["experiments", "--trials", trials, "--out", str(tmp_path)]) == 2
    assert "--trials" in capsys.readouterr().err


def test_the_interval_is_students_t_on_the_mean():
    s = tr.interval([1.0, 2.0, 3.0, 4.0])
    assert s["n"] == 4 and s["mean"] == 2.5
    assert s["std"] == pytest.approx(math.sqrt(5 / 3))
    half = 3.182446305284263 * math.sqrt(5 / 3) / 2  # t(0.975, 3 dof) from the tables
    assert s["ci95"] == pytest.approx([2.5 - half, 2.5 + half])
    assert tr.interval([2.0]) == {"n": 1, "mean": 2.0, "std": None, "ci95": None}
    assert tr.interval([float("nan"), 1.0, 3.0])["n"] == 2  # a NaN is no trial


def test_trial_seeds_keep_the_scenarios_own_seed_first_and_differ():
    seeds = [tr.trial_seed(1, k) for k in range(50)]
    assert seeds[0] == 1 and len(set(seeds)) == 50
    assert all(0 <= s < 2**31 for s in seeds)
    assert seeds == [tr.trial_seed(1, k) for k in range(50)]


def test_the_trials_section_shows_mean_spread_and_interval():
    t = {
        "n": 3,
        "interval": tr.INTERVAL,
        "scenarios": {
            "circle": {
                "settle_s": 30.0,
                "seeds": [1, 2, 3],
                "oisac": {m: tr.interval([0.01, 0.02, 0.03]) for m in tr.SCENARIO_METRICS},
            }
        },
        "braking": [{"v_l": 0.3, "oisac": tr.interval([0.02, 0.03, 0.04])}],
    }
    text = "\n".join(trials_section(t))
    assert "| circle (after 30 s) | oisac | 0.0200 +- 0.0100 [" in text
    assert "Student t" in text and "| 0.3 | 0.0300 +- 0.0100 [" in text


def test_the_engine_needs_no_dask_for_one_worker():
    engine = Sweep(1)
    with engine:
        assert engine.kind == "in-process" and engine.dashboard_link is None
        assert "in this process" in engine.describe()
    assert engine._client is None
