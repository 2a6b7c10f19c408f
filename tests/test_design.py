"""``oisac design``: the layout space, the bisection, and a tiny search end to end."""

import io
import itertools
import json
from dataclasses import replace

import pytest

from oisac.cli.design import LAYOUT_FILE, REPORT_FILE, RESULTS_FILE, design
from oisac.cli.main import main
from oisac.errors import InputError
from oisac.experiments.design import (
    DEFAULT_CANDIDATE,
    DesignParams,
    Panel,
    PointCount,
    build_layout,
    candidates,
    distance_grid,
    parse_screen,
)
from oisac.experiments.design_search import Bisection
from oisac.link.layout import CODEWORD_CELLS, ScreenLayout
from oisac.link.layout_file import load_layout
from oisac.sensing.camera import CameraIntrinsics, save_camera_info

PANEL_156 = "0.3442x0.1936@1920x1080"

#: Two candidates (the default and taller markers), two final angles, a coarse grid, few frames.
TINY = DesignParams(
    marker_heights=(0.37,),
    marker_aspects=(1.125,),
    cells_x=(12,),
    quiet_modules=(1.0,),
    screen_angles=(60.0,),
    final_angles=(60.0, 0.0),
    screen_frames=3,
    final_frames=5,
    finalists=1,
    step=1.3,
)


def test_the_space_holds_the_default_and_keeps_the_data_rate():
    panel = parse_screen(PANEL_156)
    assert build_layout(panel, DEFAULT_CANDIDATE) == ScreenLayout()
    found = candidates(panel, DesignParams())
    assert found[0] == (DEFAULT_CANDIDATE, ScreenLayout())
    assert len({lay.layout_id for _, lay in found}) == len(found) == 72
    for _, lay in found:
        assert lay.cells_x * lay.cells_y == CODEWORD_CELLS and lay.copies == 2
        assert Panel.of(lay) == panel
    # another panel: the default's proportions on it
    small = build_layout(parse_screen("0.1535x0.0899@1024x600"), DEFAULT_CANDIDATE)
    assert (small.marker_h_px, small.marker_w_px, small.cells_x) == (200, 225, 12)
    grid = distance_grid(panel, CameraIntrinsics.default(), DesignParams())
    assert grid[0] < 1.0 < 3.0 < grid[-1] and all(b > a for a, b in itertools.pairwise(grid))


@pytest.mark.parametrize("text", ["0x0@1x1", "abc", "0.3x0.3@1920x1080", "0.3442x0.1936@1920x"])
def test_bad_screens_are_one_line_errors(text):
    with pytest.raises(InputError, match="--screen"):
        parse_screen(text)


def _count(passed):
    return (PointCount(10, 10, 0 if passed else 5, 0, passed),)


@pytest.mark.parametrize("guess", [None, 0, 7, 19])
def test_bisection_finds_the_last_passing_index(guess):
    for edge in (-1, 0, 6, 12, 19):
        run = Bisection(20, guess=guess)
        while not run.done:
            i = run.next_probe()
            run.record(i, _count(i <= edge))
        assert (run.lo, run.hi) == (edge, edge + 1)
        assert len(run.probes) <= 9


def test_a_tiny_search_end_to_end(tmp_path, capsys):
    out = io.StringIO()
    first = tmp_path / "first"
    assert design(PANEL_156, None, first, seed=3, out=out, params=TINY) == 0
    assert "today's default" in out.getvalue()
    # the layout file reads back, with `oisac layout --check` too
    found = load_layout(first / LAYOUT_FILE)
    capsys.readouterr()
    assert main(["layout", "--check", str(first / LAYOUT_FILE)]) == 0
    assert json.loads(capsys.readouterr().out)["layout_id"] == found.layout_id
    results = json.loads((first / RESULTS_FILE).read_text())
    assert results["best_layout_id"] == found.layout_id
    assert results["best_range_m"] >= results["default_range_m"]
    report = (first / REPORT_FILE).read_text()
    default_row = f"| today's default | {ScreenLayout().layout_id} | {results['default_range_m']:.2f} |"
    assert default_row in report
    assert f"| {found.layout_id} | {results['best_range_m']:.2f} |" in report
    assert "## The front explored: 2 candidates" in report
    # the same seed gives the same results, on a local Dask cluster too
    again = tmp_path / "again"
    assert design(PANEL_156, None, again, seed=3, workers=2, out=io.StringIO(), params=TINY) == 0
    assert json.loads((again / RESULTS_FILE).read_text()) == results
    assert (again / LAYOUT_FILE).read_text() == (first / LAYOUT_FILE).read_text()
    # a resumed search loads every task and gives the same results
    resumed = io.StringIO()
    assert design(PANEL_156, None, first, seed=3, out=resumed, resume=True, params=TINY) == 0
    assert json.loads((first / RESULTS_FILE).read_text()) == results
    assert f"{results['tasks']} tasks resumed" in resumed.getvalue()


def test_a_camera_file_sets_the_grid(tmp_path):
    cam = CameraIntrinsics(1280, 720, 930.0, 930.0, 640.0, 360.0)
    path = tmp_path / "webcam.yaml"
    save_camera_info(cam, path)
    small = replace(TINY, screen_frames=2, final_frames=2, step=1.6, finalists=1)
    assert design(PANEL_156, path, tmp_path / "cam", out=io.StringIO(), params=small) == 0
    results = json.loads((tmp_path / "cam" / RESULTS_FILE).read_text())
    assert results["camera"]["width"] == 1280 and results["grid_m"][0] > 1.0
    assert "webcam.yaml" in (tmp_path / "cam" / REPORT_FILE).read_text()


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--screen", "0x0@1x1"], "--screen"),
        (["--screen", PANEL_156, "--camera", "/nonexistent/camera.yaml"], "--camera"),
        (["--screen", PANEL_156, "--frames", "0"], "--frames"),
        (["--screen", PANEL_156, "--workers", "0"], "--workers"),
    ],
)
def test_bad_input_is_a_one_line_error_and_exit_2(tmp_path, capsys, args, needle):
    assert main(["design", *args, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("oisac: error:") and needle in err and err.count("\n") == 1
    assert "Traceback" not in err
