"""The sweep engine against the process pool it replaced, and its overhead per task.

1. ``oisac experiments --quick --workers 2`` from two clean clones side by side: the commit
   before the engine (``--pool-commit``, a ProcessPoolExecutor per stage) and ``--dask-commit``
   (the Dask engine, a LocalCluster of 2 workers), alternating, ``--rounds`` times each. The two
   runs' metrics.json must be equal except for the elapsed time.
2. The engine's own cost: ``--tasks`` empty tasks through a local cluster of 2 workers, in this
   process, and the cluster's start and stop.

Run from the repository root::

    python benchmarks/bench_sweep.py --rounds 1 --tasks 2000
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]


def _clone(commit: str, into: Path, repo: Path = REPO) -> Path:
    subprocess.run(["git", "clone", "-q", str(repo), str(into)], check=True)
    subprocess.run(["git", "-C", str(into), "checkout", "-q", commit], check=True)
    return into


def _experiments(clone: Path, out: Path) -> dict[str, Any]:
    env = {**os.environ, "PYTHONPATH": str(clone / "src")}
    env.pop("DASK_SCHEDULER_ADDRESS", None)
    cmd = [sys.executable, "-m", "oisac.cli.main", "experiments", "--quick", "--workers", "2"]
    cmd += ["--out", str(out)]
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    ru0 = os.times()
    subprocess.run(cmd, env=env, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ru1 = os.times()
    wall = time.perf_counter() - t0
    cpu = (ru1.children_user - ru0.children_user) + (ru1.children_system - ru0.children_system)
    return {"wall_s": wall, "cpu_s": cpu, "load_before": load0, "load_after": os.getloadavg()[0]}


def _same_metrics(a: Path, b: Path) -> bool:
    ma, mb = (json.loads((p / "metrics.json").read_text()) for p in (a, b))
    for m in (ma, mb):
        m.pop("elapsed_s", None)
    return bool(ma == mb)


def _overhead(tasks: int, src: Path) -> dict[str, float]:
    sys.path.insert(0, str(src))
    from oisac.experiments.sweep import Sweep, Task, task_key
    from oisac.experiments.sweep_workers import noop

    jobs = [Task(task_key(noop, i), noop, (i,)) for i in range(tasks)]
    inproc = Sweep(1)
    t0 = time.perf_counter()
    inproc.run(jobs)
    t_in = time.perf_counter() - t0
    t0 = time.perf_counter()
    engine = Sweep(2)
    engine.start()
    t_start = time.perf_counter() - t0
    engine.run(jobs[:50])  # the workers' first tasks import the task's module
    t0 = time.perf_counter()
    engine.run(jobs)
    t_run = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as tmp:
        from oisac.experiments.sweep import ResultStore

        store = ResultStore(Path(tmp))
        t0 = time.perf_counter()
        engine.run(jobs, store)
        t_store = time.perf_counter() - t0
    t0 = time.perf_counter()
    engine.close()
    t_close = time.perf_counter() - t0
    return {
        "in_process_ms_per_task": 1e3 * t_in / tasks,
        "local_cluster_ms_per_task": 1e3 * t_run / tasks,
        "local_cluster_with_store_ms_per_task": 1e3 * t_store / tasks,
        "cluster_start_s": t_start,
        "cluster_close_s": t_close,
    }


def _braking_cpu(src: Path) -> list[dict[str, Any]]:
    """CPU time and page faults of 12 braking runs: in this process, and on a local cluster of 2
    workers with and without Dask's MALLOC_TRIM_THRESHOLD_ (each in a fresh process)."""
    code = (
        "import resource, sys\n"
        "from oisac.experiments import ekf_tuning as et, formation as fm, sweep\n"
        "def main():\n"
        "    mode = sys.argv[1]\n"
        "    if mode == 'trim':  # leave Dask's default in place\n"
        "        sweep.TRIM_ENVIRON = 'distributed.nanny.pre-spawn-environ.OISAC_UNUSED'\n"
        "    with sweep.Sweep(1 if mode == 'in-process' else 2) as e:\n"
        "        fm.braking_sweep(et.tuned_ekf(), levels=(0.2, 0.5), trials=2, workers=e)\n"
        "    r = [resource.getrusage(w) for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)]\n"
        "    print(sum(x.ru_utime + x.ru_stime for x in r), sum(x.ru_minflt for x in r))\n"
        "if __name__ == '__main__':\n"
        "    main()\n"
    )
    env = {**os.environ, "PYTHONPATH": str(src)}
    rows = []
    for mode in ("in-process", "local cluster", "trim"):
        out = subprocess.run(
            [sys.executable, "-c", code, mode], env=env, check=True, capture_output=True, text=True
        )
        cpu, faults = out.stdout.split()
        rows.append({"mode": mode, "cpu_s": float(cpu), "minor_faults": int(faults)})
        print(json.dumps(rows[-1]), flush=True)
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    p.add_argument("--pool-commit", default="8bdd77e^", help="the last commit with the process pools")
    p.add_argument("--dask-commit", default="HEAD", help="a commit with the Dask engine")
    p.add_argument("--repo", type=Path, default=REPO, help="the repository to clone both commits from")
    p.add_argument("--rounds", type=int, default=1, help="runs of each, alternating")
    p.add_argument("--tasks", type=int, default=2000, help="empty tasks for the overhead")
    p.add_argument("--skip-experiments", action="store_true", help="only the overhead (and --braking-cpu)")
    p.add_argument("--braking-cpu", action="store_true", help="also the CPU time of 12 braking runs, 3 ways")
    args = p.parse_args()
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="bench_sweep_") as tmp:
        base = Path(tmp)
        if not args.skip_experiments:
            clones = {
                "process pool": _clone(args.pool_commit, base / "pool", args.repo),
                "Dask LocalCluster": _clone(args.dask_commit, base / "dask", args.repo),
            }
            outs: dict[str, Path] = {}
            for k in range(args.rounds):
                for name, clone in clones.items():
                    out = base / f"out_{name.split()[0]}_{k}"
                    rows.append({"engine": name, "round": k, **_experiments(clone, out)})
                    outs[name] = out
                    print(json.dumps(rows[-1]), flush=True)
            same = _same_metrics(*outs.values())
            print(f"metrics.json equal (but for elapsed_s): {same}")
        src = base / "dask" / "src" if not args.skip_experiments else REPO / "src"
        print(json.dumps(_overhead(args.tasks, src), indent=1))
        if args.braking_cpu:
            _braking_cpu(src)
    if rows:
        print("\n| engine | round | wall (s) | CPU of children (s) | load before | load after |")
        print("|---|---|---|---|---|---|")
        for r in rows:
            print(
                f"| {r['engine']} | {r['round']} | {r['wall_s']:.1f} | {r['cpu_s']:.1f} "
                f"| {r['load_before']:.1f} | {r['load_after']:.1f} |"
            )


if __name__ == "__main__":
    main()
