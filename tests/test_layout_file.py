"""Layout files: TOML round trip, strict checks, the layout id in the packet's check, the CLI paths."""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import pickle
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from oisac.cli import live
from oisac.cli.main import main
from oisac.errors import ConfigError, DecodeError, InputError
from oisac.experiments import link_bench as lb
from oisac.link.auth import FreshnessVerifier, LinkKey
from oisac.link.codec import decode_default, encode_default
from oisac.link.layout import FIELD_RANGES, ScreenLayout
from oisac.link.layout_file import format_layout, load_layout, parse_layout, save_layout
from oisac.link.packet import Packet, VelocityLimits
from oisac.link.receiver import Receiver
from oisac.link.transmitter import FrameRenderer
from oisac.sensing.geometry import RelativePose
from oisac.sim.camera_model import CameraEffects, CameraModel

DEFAULT = ScreenLayout()
PAPER = ScreenLayout.paper()
CHANGED = ScreenLayout(copies=3, cells_x=24, cells_y=4, quiet_modules=0.5, marker_h_px=330)
#: Same pixels as the default, on a panel 10% larger: without the check it decodes, at a wrong range.
SCALED = dataclasses.replace(
    DEFAULT,
    width_m=DEFAULT.width_m * 1.1,
    height_m=DEFAULT.height_m * 1.1,
    l1_m=DEFAULT.l1_m * 1.1,
    l2_m=DEFAULT.l2_m * 1.1,
)
OTHERS = {
    "copies 3": ScreenLayout(copies=3),
    "copies 1": ScreenLayout(copies=1),
    "grid 24x4": ScreenLayout(cells_x=24, cells_y=4),
    "grid 8x12": ScreenLayout(cells_x=8, cells_y=12),
    "10% larger panel": SCALED,
}
KEY = LinkKey(bytes(range(32)))
LIMITS = VelocityLimits()
PACKET = Packet(0.3, -0.1, 7, (1, -1))


def _frame_text(layout: ScreenLayout = DEFAULT) -> str:
    return format_layout(layout)


# --- the file: round trip and checks -------------------------------------------------------------


@pytest.mark.parametrize(
    "layout", [DEFAULT, PAPER, CHANGED, SCALED], ids=["default", "paper", "changed", "scaled"]
)
def test_round_trip_reads_back_the_same_layout_and_id(tmp_path, layout):
    path = tmp_path / "layout.toml"
    save_layout(layout, path, "a test layout")
    back = load_layout(path)
    assert back == layout and back.layout_id == layout.layout_id
    assert [type(getattr(back, f)) for f in FIELD_RANGES] == [type(getattr(layout, f)) for f in FIELD_RANGES]
    assert path.read_text().startswith("# a test layout\n")
    assert load_layout(path) != (DEFAULT if layout != DEFAULT else PAPER)


def test_layout_ids_are_stable_digests_of_the_fields():
    # fixed here: a layout file means the same id on every robot and every version
    assert DEFAULT.layout_id == "90d16f" and PAPER.layout_id == "cb0562"
    assert ScreenLayout(quiet_modules=1).layout_id == DEFAULT.layout_id  # 1 and 1.0 are one value
    ids = {lay.layout_id for lay in (DEFAULT, PAPER, CHANGED, *OTHERS.values())}
    assert len(ids) == 2 + 1 + len(OTHERS)
    assert DEFAULT.check_mask == b"\0\0\0" and PAPER.check_mask != b"\0\0\0"
    assert pickle.loads(pickle.dumps(CHANGED)) == CHANGED  # sweep tasks carry it to workers


def _edit(key: str, value: str) -> str:
    lines = [
        f"{key} = {value}" if line.startswith(f"{key} = ") else line for line in _frame_text().splitlines()
    ]
    return "\n".join(lines) + "\n"


BAD = {
    "unknown key": (_frame_text() + "colour = 1\n", "unknown key 'colour'"),
    "a table": (_frame_text() + "[panel]\nwidth_px = 1\n", "unknown table 'panel'"),
    "missing key": (_frame_text().replace("copies = 2\n", ""), "missing key 'copies'"),
    "float for a count": (_edit("copies", "2.0"), "copies must be an integer"),
    "bool for a count": (_edit("cells_x", "true"), "cells_x must be an integer"),
    "string for a length": (_edit("width_m", '"0.34"'), "width_m must be a number"),
    "count out of range": (_edit("copies", "9"), r"copies must be an integer in \[1, 8\], got 9"),
    "length out of range": (_edit("l1_m", "-0.2"), r"l1_m must be a number in \[0.001, 10\]"),
    "not finite": (_edit("quiet_modules", "nan"), "quiet_modules must be a number"),
    "even stripes": (_edit("stripes_short", "2"), "stripes_short must be odd"),
    "grid not the codeword": (_edit("cells_x", "8"), "cells_x x cells_y must be 96 cells"),
    "markers too large": (_edit("marker_h_px", "500"), "markers do not fit"),
    "pixels not square": (_edit("width_m", "0.5"), "pixels must be square"),
    "format": (_frame_text().replace("format = 1", "format = 2"), "format must be 1"),
    "not TOML": ("width_px = = 3\n", "not valid TOML"),
}


@pytest.mark.parametrize("name", list(BAD))
def test_bad_layout_files_are_one_line_errors_naming_the_key(tmp_path, name):
    text, match = BAD[name]
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=match) as err:
        load_layout(path)
    message = str(err.value)
    assert "\n" not in message and message.startswith(f"layout file {path}: ")


def test_unreadable_layout_files(tmp_path):
    big = tmp_path / "big.toml"
    big.write_text(_frame_text() + "#" * (64 << 10))
    binary = tmp_path / "bin.toml"
    binary.write_bytes(b"\xff\xfe" + b"x" * 10)
    for path, match in (
        (big, "over the limit"),
        (binary, "not UTF-8"),
        (tmp_path, "a directory"),
        (tmp_path / "none.toml", "cannot read"),
        (Path("/dev/zero"), "not a regular file"),
    ):
        with pytest.raises(ConfigError, match=match):
            load_layout(path)


def test_direct_construction_checks_types_and_ranges():
    for kwargs, match in (
        ({"copies": 0}, "ScreenLayout: copies"),
        ({"width_px": True}, "width_px must be an integer"),
        ({"cells_x": 16, "cells_y": 6, "copies": 2}, None),
        ({"cells_x": 16, "cells_y": 8}, "96 cells"),
    ):
        if match is None:
            assert ScreenLayout(**kwargs).rows_total == 12
            continue
        with pytest.raises(InputError, match=match):
            ScreenLayout(**kwargs)
    with pytest.raises(ConfigError, match="unknown key 'width'"):
        parse_layout(_frame_text().replace("width_px", "width"))


# --- the layout id in the packet's check --------------------------------------------------------


def test_the_default_layout_leaves_every_packet_bit_for_bit_unchanged():
    # from the code before layouts were checked (commit 6dfaf42)
    bits = np.packbits(encode_default(PACKET, LIMITS, layout_mask=DEFAULT.check_mask)).tobytes().hex()
    assert bits == "4007bfd00783a16df9a6211e"
    keyed = encode_default(PACKET, LIMITS, KEY, 4103, DEFAULT.check_mask)
    assert np.packbits(keyed).tobytes().hex() == "6007bfd0079aba0e8fb3574a"
    frame = FrameRenderer(DEFAULT).render(PACKET)
    assert hashlib.sha256(frame.tobytes()).hexdigest()[:16] == "7097cd8ae482dd3e"
    frame = FrameRenderer(DEFAULT, key=KEY, counter=4103).render(PACKET)
    assert hashlib.sha256(frame.tobytes()).hexdigest()[:16] == "094c4d92a8e50c6e"


def test_a_packet_checked_with_another_layout_is_refused_by_the_codec():
    bits = encode_default(PACKET, LIMITS, layout_mask=CHANGED.check_mask)
    assert decode_default(bits, None, LIMITS, layout_mask=CHANGED.check_mask).v == pytest.approx(
        0.3, abs=1e-3
    )
    for mask in (None, PAPER.check_mask, SCALED.check_mask):
        with pytest.raises(DecodeError, match="crc mismatch"):
            decode_default(bits, None, LIMITS, layout_mask=mask)
    keyed = encode_default(PACKET, LIMITS, KEY, 5, CHANGED.check_mask)
    with pytest.raises(DecodeError, match="authentication failed"):
        decode_default(keyed, None, LIMITS, FreshnessVerifier(KEY), DEFAULT.check_mask)
    assert decode_default(keyed, None, LIMITS, FreshnessVerifier(KEY), CHANGED.check_mask).seq == 5


@pytest.mark.parametrize("name", list(OTHERS))
@pytest.mark.parametrize("keyed", [False, True], ids=["crc", "mac"])
def test_a_frame_of_one_layout_is_refused_by_a_receiver_holding_another(name, keyed):
    other = OTHERS[name]
    key = KEY if keyed else None
    for shown, held in ((DEFAULT, other), (other, DEFAULT)):
        frame = FrameRenderer(shown, key=key).render(PACKET)
        refused = Receiver(held, key=key).receive(frame)
        assert refused.status == "bad_packet" and refused.packet is None  # found, never misread
        accepted = Receiver(shown, key=key).receive(frame)
        assert accepted.status == "ok" and accepted.packet is not None
        assert accepted.packet.v == pytest.approx(0.3, abs=1e-3)
        assert accepted.packet.seq == (0 if keyed else 7)  # with a key: the counter


def test_same_pixels_on_a_larger_panel_through_the_camera():
    # the receiver finds the same screen either way: only the check tells the panels apart
    frame = FrameRenderer(SCALED).render(PACKET)
    shot = CameraModel(np.random.default_rng(3), layout=SCALED).capture(
        frame, RelativePose.from_screen_distance(1.2, 0.3), CameraEffects()
    )
    refused = Receiver(DEFAULT).receive(shot.image)
    assert refused.status == "bad_packet" and refused.reason == "crc mismatch"
    got = Receiver(SCALED).receive(shot.image)
    assert got.status == "ok" and got.packet is not None and got.packet.seq == 7


# --- the command line ---------------------------------------------------------------------------


def test_layout_command_writes_the_built_in_layouts(tmp_path, capsys):
    for mode, layout in (("default", DEFAULT), ("paper", PAPER)):
        path = tmp_path / f"{mode}.toml"
        assert main(["layout", "--mode", mode, "-o", str(path)]) == 0
        assert load_layout(path) == layout
        assert f"layout id {layout.layout_id}" in capsys.readouterr().out
        assert main(["layout", "--check", str(path)]) == 0
        assert json.loads(capsys.readouterr().out) == {"file": str(path), "layout_id": layout.layout_id}
    assert main(["layout"]) == 0
    assert parse_layout(capsys.readouterr().out) == DEFAULT
    bad = tmp_path / "bad.toml"
    bad.write_text(_edit("copies", "0"))
    for args in (["layout", "--check", str(bad)], ["layout", "-o", str(tmp_path / "no" / "x.toml")]):
        assert main(args) == 2
        err = capsys.readouterr().err
        assert err.startswith("oisac: error: ") and err.count("\n") == 1


@pytest.fixture()
def changed_file(tmp_path):
    path = tmp_path / "changed.toml"
    save_layout(CHANGED, path)
    return path


def test_frame_and_decode_with_a_layout_file(tmp_path, capsys, changed_file):
    png = tmp_path / "f.png"
    assert (
        main(
            [
                "frame",
                "--v",
                "0.3",
                "--omega",
                "-0.1",
                "--seq",
                "7",
                "--layout",
                str(changed_file),
                "-o",
                str(png),
            ]
        )
        == 0
    )
    rec = json.loads(capsys.readouterr().out)
    assert rec["layout_id"] == CHANGED.layout_id
    shown = FrameRenderer(CHANGED).render(Packet(0.3, -0.1, 7))
    assert np.array_equal(cv2.imread(str(png), cv2.IMREAD_GRAYSCALE), shown)
    assert main(["decode", str(png), "--layout", str(changed_file)]) == 0
    rec = json.loads(capsys.readouterr().out)
    assert rec["status"] == "ok" and rec["packet"]["seq"] == 7 and rec["layout_id"] == CHANGED.layout_id
    assert main(["decode", str(png), str(tmp_path / "missing.png")]) == 1
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [r["status"] for r in lines] == ["bad_packet", "error"] and lines[0]["packet"] is None
    assert {r["layout_id"] for r in lines} == {DEFAULT.layout_id}


@pytest.mark.parametrize(
    "command",
    [
        ["frame", "--v", "0", "--omega", "0", "-o", "x.png"],
        ["decode", "x.png"],
        ["tx"],
        ["rx", "--camera", "0"],
        ["link-bench", "--frames", "1"],
        ["experiments", "--quick"],
    ],
    ids=lambda c: c[0],
)
def test_every_command_refuses_a_bad_layout_file_first(tmp_path, capsys, command):
    bad = tmp_path / "bad.toml"
    bad.write_text(_edit("cells_y", "100"))
    assert main([*command, "--layout", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"layout file {bad}: cells_y must be an integer" in err


def test_link_bench_measures_the_default_mode_on_the_layout(tmp_path, capsys, changed_file):
    out = tmp_path / "lb"
    args = ["link-bench", "--frames", "2", "--distances", "1.0", "--angles", "0", "--workers", "1"]
    assert main([*args, "--out", str(out), "--layout", str(changed_file)]) == 0
    assert f"Default mode's layout: id {CHANGED.layout_id}" in capsys.readouterr().out
    data = json.loads((out / "link_bench.json").read_text())
    assert data["layout"]["id"] == CHANGED.layout_id and data["layout"]["copies"] == 3
    assert {p["mode"] for p in data["points"]} == {"paper", "default"}
    # the tasks: the layout only in the default mode's, and the built-in layout's keys unchanged
    seen = []

    class Engine:
        def run(self, tasks, store, record):
            seen.extend(tasks)
            return []

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return None

    monkey = pytest.MonkeyPatch()
    monkey.setattr(lb, "engine_for", lambda workers: Engine())
    try:
        lb.run_link_bench(2, (1.0,), (), workers=1, layout=CHANGED)
        lb.run_link_bench(2, (1.0,), (), workers=1)
    finally:
        monkey.undo()
    with_layout, without = seen[:2], seen[2:]
    assert [t.kwargs.get("layout") for t in with_layout] == [None, CHANGED]
    assert "layout" not in without[1].kwargs and with_layout[0].key == without[0].key
    assert with_layout[1].key != without[1].key
    point = lb.run_point(*with_layout[1].args, **with_layout[1].kwargs)
    assert point.in_view == 2
    # the built-in layout from a file measures exactly what no file does: the seeds do not change
    args = ("distance", "default", 1.5, 0.0, 3, [7, 1])
    assert lb.run_point(*args, layout=ScreenLayout()) == lb.run_point(*args)


def test_experiments_hands_the_layout_to_the_link_tables(tmp_path, monkeypatch, changed_file):
    from oisac.experiments import report

    got = {}

    def fake(out, quick, engine, progress, trials=None, resume=False, layout=None):
        got["layout"] = layout
        return {"goals": [], "elapsed_s": 0.0}

    monkeypatch.setattr(report, "run_experiments", fake)
    args = ["experiments", "--quick", "--workers", "1", "--out", str(tmp_path / "e")]
    assert main([*args, "--layout", str(changed_file)]) == 0
    assert got["layout"] == CHANGED
    assert main(args) == 0 and got["layout"] is None
    # the link tables take it to their points' tasks
    stages = []
    monkeypatch.setattr(
        lb, "run_link_bench", lambda frames, **kw: stages.append((frames, kw["layout"])) or []
    )
    monkeypatch.setattr(lb, "plot_link_bench", lambda points, path: None)
    _, entry = lb.link_tables(tmp_path / "p.png", True, 1, lambda name, total: print, None, CHANGED)
    assert stages == [(30, CHANGED)] and entry["layout"]["id"] == CHANGED.layout_id


def test_rx_reads_frames_of_its_layout_only(tmp_path, capsys, changed_file):
    rng = np.random.default_rng(5)
    camera = CameraModel(rng, layout=CHANGED)
    renderer = FrameRenderer(CHANGED)
    for k in range(3):
        shot = camera.capture(
            renderer.render(Packet(0.1 * k, 0.0, k)), RelativePose.from_screen_distance(1.0), CameraEffects()
        )
        cv2.imwrite(str(tmp_path / f"cam{k:03d}.png"), shot.image)
    pattern = str(tmp_path / "cam%03d.png")
    out = io.StringIO()
    assert live.rx(pattern, "default", None, out=out, layout=CHANGED) == 0
    records = [json.loads(line) for line in out.getvalue().splitlines()]
    assert [r["packet"]["seq"] for r in records] == [0, 1, 2]
    assert {r["layout_id"] for r in records} == {CHANGED.layout_id}
    assert main(["rx", "--camera", pattern]) == 0
    records = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert len(records) == 3 and all(r["status"] != "ok" and r["packet"] is None for r in records)
    assert main(["rx", "--camera", pattern, "--layout", str(changed_file), "--frames", "1"]) == 0
    assert json.loads(capsys.readouterr().out)["status"] == "ok"


class _Window:
    """What tx needs of its window: frames kept instead of shown."""

    def __init__(self) -> None:
        self.frames: list[np.ndarray] = []

    @property
    def shown(self) -> int:
        return len(self.frames)

    def show(self, frame: np.ndarray) -> None:
        self.frames.append(frame.copy())

    def run_until(self, done) -> None:
        end = time.monotonic() + 20
        while not done() and time.monotonic() < end:
            time.sleep(0.01)


def test_tx_shows_frames_of_its_layout(monkeypatch, capsys, changed_file):
    window = _Window()
    monkeypatch.setattr(live, "_window", lambda windowed: window)
    monkeypatch.setattr(sys, "stdin", io.StringIO("0.3 -0.1\n"))
    assert main(["tx", "--layout", str(changed_file)]) == 0
    assert f"oisac tx: layout id {CHANGED.layout_id}" in capsys.readouterr().err
    assert window.shown == 2  # the static frame and the packet's, in either order
    assert {f.shape for f in window.frames} == {(CHANGED.height_px, CHANGED.width_px)}
    got = [Receiver(CHANGED).receive(f) for f in window.frames]
    ok = [r for r in got if r.status == "ok"]
    assert len(ok) == 1 and ok[0].packet is not None and ok[0].packet.seq == 0
    assert all(Receiver().receive(f).packet is None for f in window.frames)


def test_ros_layout_parameter_is_read_and_checked(monkeypatch, tmp_path, changed_file):
    rospy = pytest.importorskip("rospy")
    from oisac.link.packet import Mode
    from oisac.ros.layout_param import layout_param

    params: dict[str, object] = {}
    monkeypatch.setattr(rospy, "get_param", lambda name, default=None: params.get(name, default))
    monkeypatch.setattr(rospy, "loginfo", lambda *a, **k: None)
    assert layout_param(Mode.DEFAULT) == DEFAULT and layout_param(Mode.PAPER) == PAPER
    params["~layout"] = str(changed_file)
    assert layout_param(Mode.DEFAULT) == CHANGED
    bad = tmp_path / "bad.toml"
    bad.write_text(_edit("copies", "12"))
    for value, match in ((str(bad), f"~layout: layout file {bad}: copies"), (3, "~layout must be the path")):
        params["~layout"] = value
        with pytest.raises(rospy.ROSInitException, match=match) as err:
            layout_param(Mode.DEFAULT)
        assert "\n" not in str(err.value)
