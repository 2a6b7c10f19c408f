import json

import pytest

from oisac.cli.main import main
from oisac.errors import InputError
from oisac.experiments.link_bench import format_table, run_link_bench


def test_small_bench_measures_both_modes_and_tables(tmp_path):
    path = tmp_path / "lb.json"
    points = run_link_bench(frames=12, distances=[1.0, 2.9], angles=[30], json_path=path)
    assert len(points) == 2 * 3
    near = [p for p in points if p.table == "distance" and p.distance_m == 1.0]
    for p in near:
        assert p.in_view == 12 and p.lost == 0 and p.wrong == 0
        assert p.point_err_p95_px is not None and p.point_err_p95_px < 1.0
    data = json.loads(path.read_text())
    assert data["frames_per_point"] == 12 and len(data["points"]) == 6
    table = format_table(points)
    assert "| 2.9 |" in table and "default PLR" in table and "paper PLR" in table


def test_bench_is_deterministic_for_a_seed():
    a = run_link_bench(frames=6, distances=[2.6], angles=[], modes=["default"], seed=4)
    b = run_link_bench(frames=6, distances=[2.6], angles=[], modes=["default"], seed=4)
    assert a == b


def test_interrupted_bench_keeps_finished_points(tmp_path):
    path = tmp_path / "lb.json"
    calls = []

    def progress(n):
        calls.append(n)
        if len(calls) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_link_bench(frames=3, distances=[1.0, 1.5, 2.0], angles=[], json_path=path, progress=progress)
    assert len(json.loads(path.read_text())["points"]) == 2


def test_bad_bench_arguments():
    with pytest.raises(InputError, match="frames"):
        run_link_bench(frames=0)
    with pytest.raises(InputError, match="distances"):
        run_link_bench(frames=1, distances=[50.0])
    with pytest.raises(InputError, match="mode"):
        run_link_bench(frames=1, modes=["turbo"])


def test_cli_link_bench_writes_outputs(tmp_path, capsys):
    code = main(
        [
            "link-bench",
            "--frames",
            "3",
            "--out",
            str(tmp_path),
            "--workers",
            "1",
            "--distances",
            "1.0",
            "--angles",
            "0",
        ]
    )
    assert code == 0
    for name in ("link_bench.json", "link_bench.md", "link_bench.png"):
        assert (tmp_path / name).stat().st_size > 0
    assert "distance (m)" in capsys.readouterr().out
