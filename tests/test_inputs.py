"""Hostile inputs (issue 13, part 5): each is a one-line error, exit code non-zero, in bounded memory.

The inputs that would hang or take gigabytes without the limits (a 30000 x 30000 PNG, a YAML
alias bomb, ``/dev/zero``, a FIFO, deep nesting) run the CLI in a child process under an
address-space limit, with a hang guard, and the child reports its peak RSS. The others call
:func:`oisac.cli.main.main` in this process and measure with ``tracemalloc``. Nothing here
asserts wall-clock time (that belongs to benchmarks).
"""

from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
import tracemalloc
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest

import oisac
from oisac.cli.main import main
from oisac.errors import ConfigError, InputError
from oisac.files import (
    MAX_CONFIG_BYTES,
    MAX_IMAGE_BYTES,
    MAX_IMAGE_PIXELS,
    check_image,
    image_size,
    one_line,
    read_bounded,
)
from oisac.link.auth import LinkKey
from oisac.sensing.camera import CameraIntrinsics, load_camera_info, save_camera_info

MEMORY_LIMIT = 200 << 20  # bytes: the bound on each input
GUARD_AS = 3 << 30  # the child's address space: a regression fails instead of taking the machine
HANG_GUARD_S = 60.0  # not a timing assert: only so that a regression cannot hang the suite

CHILD = r"""
import json, os, resource, sys
limit = int(os.environ["OISAC_TEST_AS"])
resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
from oisac.cli.main import main
code = 1
try:
    code = main(sys.argv[1:])
finally:
    # the peak of this process's own memory: VmHWM (ru_maxrss would also count the parent's
    # high-water mark, which Linux folds in at exec, and pytest's grows over a whole run)
    with open("/proc/self/status") as status:
        hwm = next(int(line.split()[1]) for line in status if line.startswith("VmHWM:"))
    with open(os.environ["OISAC_TEST_STATS"], "w") as fh:
        json.dump({"maxrss_kb": hwm}, fh)
sys.exit(code)
"""


def _child(args: list[str], tmp_path: Path) -> tuple[int, str, int]:
    """Run ``oisac ARGS`` in a child process: exit code, stderr, peak RSS in bytes."""
    stats = tmp_path / "child_stats.json"
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "OISAC_KEY")}
    env.update(
        PYTHONPATH=str(Path(oisac.__file__).parents[1]),  # the oisac under test
        OISAC_TEST_AS=str(GUARD_AS),
        OISAC_TEST_STATS=str(stats),
        OMP_NUM_THREADS="1",
        OPENBLAS_NUM_THREADS="1",
        MALLOC_ARENA_MAX="2",
    )
    proc = subprocess.run(
        [sys.executable, "-c", CHILD, *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=HANG_GUARD_S,
        cwd=tmp_path,
        check=False,
    )
    peak = json.loads(stats.read_text())["maxrss_kb"] * 1024
    return proc.returncode, proc.stderr, peak


def _one_line(err: str, *words: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err[:2000]
    line = lines[0]
    assert line.startswith("oisac"), line
    assert "Traceback" not in line and len(line) <= 400, line
    for word in words:
        assert word in line, line
    return line


def _in_process(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    """``main(argv)`` here: exit code and stderr; asserts its traced peak stays under the limit."""
    tracemalloc.start()
    try:
        code = main(argv)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < MEMORY_LIMIT
    return code, capsys.readouterr().err


# ---- crafted files ------------------------------------------------------------------------


def _png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def huge_png(path: Path, width: int = 30000, height: int = 30000) -> Path:
    """A valid PNG header claiming ``width`` x ``height`` gray pixels, with only a few rows of data."""
    rows = zlib.compress(b"\x00" * (width + 1) * 16, 9)  # a decoder would allocate the whole image
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    path.write_bytes(
        b"\x89PNG\r\n\x1a\n"
        + _png_chunk(b"IHDR", ihdr)
        + _png_chunk(b"IDAT", rows)
        + _png_chunk(b"IEND", b"")
    )
    return path


def alias_bomb(path: Path) -> Path:
    """A "billion laughs" camera file: 9^9 strings from a few hundred bytes, in the matrix's data."""
    lines = [
        "image_width: 640",
        "image_height: 480",
        'a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]',
    ]
    for k in range(1, 9):
        prev, cur = chr(ord("a") + k - 1), chr(ord("a") + k)
        lines.append(f"{cur}: &{cur} [" + ",".join([f"*{prev}"] * 9) + "]")
    lines.append("camera_matrix: {rows: 3, cols: 3, data: *i}")
    path.write_text("\n".join(lines) + "\n")
    return path


def _key_file(tmp_path: Path) -> Path:
    path = tmp_path / "link.key"
    path.write_text(LinkKey.generate().hex() + "\n")
    return path


def _image(tmp_path: Path) -> Path:
    path = tmp_path / "small.png"
    cv2.imwrite(str(path), np.zeros((48, 64), np.uint8))
    return path


def _special(tmp_path: Path, kind: str) -> str:
    if kind == "zero":
        return "/dev/zero"
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    return str(fifo)


# ---- the inputs -------------------------------------------------------------------


def test_a_30000_by_30000_png_is_refused_from_its_header(tmp_path):
    png = huge_png(tmp_path / "huge.png")
    assert png.stat().st_size < 1 << 20
    code, err, peak = _child(["decode", str(png)], tmp_path)
    assert code != 0
    _one_line(err, "30000x30000", "too large")
    assert peak < MEMORY_LIMIT


def test_a_video_source_over_the_pixel_limit_is_refused(tmp_path):
    code, err, peak = _child(["rx", "--camera", str(huge_png(tmp_path / "huge.png"))], tmp_path)
    assert code != 0
    _one_line(err, "huge.png")
    assert peak < MEMORY_LIMIT


def test_a_yaml_alias_bomb_as_camera_file_is_refused(tmp_path):
    bomb = alias_bomb(tmp_path / "bomb.yaml")
    assert bomb.stat().st_size < 600
    code, err, peak = _child(["decode", str(_image(tmp_path)), "--camera", str(bomb)], tmp_path)
    assert code != 0
    _one_line(err, "bomb.yaml", "aliases are not allowed")
    assert peak < MEMORY_LIMIT


@pytest.mark.parametrize("kind", ["zero", "fifo"])
@pytest.mark.parametrize("role", ["key", "camera", "scenario", "image"])
def test_dev_zero_and_a_fifo_are_refused_at_once(tmp_path, kind, role):
    special = _special(tmp_path, kind)
    args = {
        "key": ["frame", "--v", "0", "--omega", "0", "-o", "f.png", "--key-file", special],
        "camera": ["decode", str(_image(tmp_path)), "--camera", special],
        "scenario": ["run", special, "--out", "out"],
        "image": ["decode", special],
    }[role]
    code, err, peak = _child(args, tmp_path)
    assert code != 0
    _one_line(err, special, "not a regular file")
    assert peak < MEMORY_LIMIT


@pytest.mark.parametrize("role", ["key", "camera", "scenario", "image"])
def test_huge_files_are_refused_unread(tmp_path, role):
    big = tmp_path / "big"
    with open(big, "wb") as fh:  # sparse: no disk space used
        fh.truncate(MAX_IMAGE_BYTES + (1 << 20))
    args = {
        "key": ["frame", "--v", "0", "--omega", "0", "-o", "f.png", "--key-file", str(big)],
        "camera": ["decode", str(_image(tmp_path)), "--camera", str(big)],
        "scenario": ["run", str(big), "--out", "out"],
        "image": ["decode", str(big)],
    }[role]
    code, err, peak = _child(args, tmp_path)
    assert code != 0
    _one_line(err, str(big), "over the limit")
    assert peak < MEMORY_LIMIT


@pytest.mark.parametrize("levels", [100_000, 30_000])
@pytest.mark.parametrize("fmt", ["yaml", "opencv-yaml", "toml"])
def test_deep_nesting_is_a_one_line_error(tmp_path, fmt, levels):
    deep = "[" * levels + "]" * levels
    if fmt == "toml":
        path = tmp_path / "deep.toml"
        path.write_text(f"a = {deep}\n")
        args = ["run", str(path), "--out", "out"]
    else:
        path = tmp_path / "deep.yaml"
        path.write_text(("%YAML:1.0\n" if fmt == "opencv-yaml" else "") + f"camera_matrix: {deep}\n")
        args = ["decode", str(_image(tmp_path)), "--camera", str(path)]
    code, err, peak = _child(args, tmp_path)
    assert code != 0
    line = _one_line(err, str(path)).replace(str(path), "<file>")
    if path.stat().st_size > MAX_CONFIG_BYTES:  # the red team's 100000 levels: refused unread
        assert "over the limit" in line
    else:  # under the size limit: refused by the parser's nesting limit, or caught RecursionError
        assert "nested" in line.lower()
    assert peak < MEMORY_LIMIT


def test_a_scenario_name_must_be_a_plain_file_name(tmp_path, capsys):
    from importlib import resources

    text = (resources.files("oisac.scenarios") / "straight.toml").read_text()
    lines = [line for line in text.splitlines() if not line.startswith("name")]
    out = tmp_path / "a" / "b" / "out"
    for name in ("../../x", "/tmp/x", ".hidden", "a/b", "x\ny", ""):
        path = tmp_path / "evil.toml"
        path.write_text(f"name = {json.dumps(name)}\n" + "\n".join(lines) + "\n")
        code, err = _in_process(["run", str(path), "--out", str(out)], capsys)
        assert code == 2
        _one_line(err, "name")
    assert not out.exists() and not list(tmp_path.rglob("x_*"))


def test_run_with_a_negative_seed(tmp_path, capsys):
    code, err = _in_process(["run", "straight", "--seed", "-1", "--out", str(tmp_path)], capsys)
    assert code == 2
    _one_line(err, "--seed", "-1")


def test_frame_with_a_huge_seq_and_a_key(tmp_path, capsys):
    argv = ["frame", "--v", "0.1", "--omega", "0", "--seq", str(2**70), "-o", str(tmp_path / "f.png")]
    code, err = _in_process([*argv, "--key-file", str(_key_file(tmp_path))], capsys)
    assert code == 2
    _one_line(err, "--seq")
    code, err = _in_process(argv, capsys)  # without a key, it is the 12-bit sequence number
    assert code == 2
    _one_line(err, "seq")
    assert not (tmp_path / "f.png").exists()


@pytest.mark.parametrize(
    "command",
    [
        ["run", "straight"],
        ["link-bench", "--frames", "1"],
        ["demo", "--frames", "1"],
        ["experiments", "--quick"],
    ],
)
@pytest.mark.parametrize("where", ["file", "under-file", "read-only"])
def test_an_unwritable_out_folder(tmp_path, capsys, command, where):
    blocker = tmp_path / "afile"
    blocker.write_text("")
    if where == "read-only":
        if os.geteuid() == 0:
            pytest.skip("root writes into read-only folders")
        target = tmp_path / "ro"
        target.mkdir(mode=0o500)
    else:
        target = blocker if where == "file" else blocker / "sub"
    code, err = _in_process([*command, "--out", str(target)], capsys)
    assert code == 2
    _one_line(err, "--out", str(target))


def test_tune_ekf_checks_its_output_before_tuning(tmp_path, capsys):
    blocker = tmp_path / "afile"
    blocker.write_text("")
    for target in (blocker / "x.json", tmp_path):
        code, err = _in_process(["tune-ekf", "--out", str(target)], capsys)
        assert code == 2
        _one_line(err, "--out", str(target))


def test_tx_without_a_display(monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("OISAC_KEY", raising=False)
    code, err = _in_process(["tx"], capsys)
    assert code == 2
    _one_line(err, "display")


# ---- more of the same kind: every number and path argument -------------------------------


@pytest.mark.parametrize(
    ("argv", "word"),
    [
        (["tx", "--udp", "0"], "--udp"),
        (["tx", "--udp", "70000"], "--udp"),
        (["rx", "--camera", "README.md", "--frames", "-1"], "--frames"),
        (["rx", "--camera", str(10**20)], "--camera"),
        (["rx", "--camera", "no-such-video.mp4"], "no-such-video.mp4"),
        (["rx", "--camera", "."], "cannot open"),
        (["link-bench", "--frames", "0", "--out", "OUT"], "--frames"),
        (["link-bench", "--seed", "-5", "--out", "OUT"], "--seed"),
        (["link-bench", "--workers", "0", "--out", "OUT"], "--workers"),
        (["demo", "--frames", "-1", "--out", "OUT"], "--frames"),
        (["experiments", "--workers", "-2", "--out", "OUT"], "--workers"),
        (["tune-ekf", "--workers", "0", "--out", "OUT/x.json"], "--workers"),
        (["run", "straight", "--seed", str(2**64), "--out", "OUT"], "--seed"),
        (["run", "straight", "--out", "OUT", "--video", "."], "--video"),
        (["frame", "--v", "0", "--omega", "0", "-o", "."], "output"),
        (["frame", "--v", "0", "--omega", "0", "-o", "nodir/x.png"], "nodir"),
        (["frame", "--v", "0", "--omega", "0", "--seq", "-1", "-o", "x.png", "--key-file", "KEY"], "--seq"),
        (["frame", "--v", "0", "--omega", "0", "-o", "x.png", "--key-file", "."], "key file"),
        (["frame", "--v", "0", "--omega", "0", "-o", "x.png", "--key-file", "missing.key"], "missing.key"),
        (["decode", "IMG", "--camera", "."], "not a regular file"),
        (["export-bag", ".", "-o", "x.bag"], "log"),
        (["ros-sim", "--scenario", "missing.toml"], "missing.toml"),
    ],
)
def test_bad_numbers_and_paths_are_one_line_errors(tmp_path, monkeypatch, capsys, argv, word):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("DISPLAY", ":0")  # tx: the argument is checked before the display is opened
    monkeypatch.delenv("OISAC_KEY", raising=False)
    key = str(_key_file(tmp_path))
    image = str(_image(tmp_path))
    argv = [
        key if a == "KEY" else image if a == "IMG" else a.replace("OUT", str(tmp_path / "o")) for a in argv
    ]
    code, err = _in_process(argv, capsys)
    assert code != 0
    _one_line(err, word)


def test_decode_reports_each_bad_image_in_place(tmp_path, capsys):
    png = huge_png(tmp_path / "huge.png")
    code, err = _in_process(
        ["decode", str(png), str(tmp_path / "missing.png"), str(_image(tmp_path))], capsys
    )
    assert code == 1
    lines = err.strip().splitlines()
    assert len(lines) == 2 and "too large" in lines[0] and "no such file" in lines[1]


def test_tx_skips_overlong_lines_without_reading_them_whole():
    import io

    from oisac.cli.checks import bounded_lines

    stream = io.StringIO("0.1 0\n" + "9" * 100_000 + "\n0.2 0\n" + "x" * 5000)
    assert list(bounded_lines(stream, 1024)) == ["0.1 0\n", "0.2 0\n"]


# ---- the pieces ---------------------------------------------------------------------------


@pytest.mark.parametrize("ext", [".png", ".jpg", ".bmp", ".tiff", ".webp", ".ppm", ".pgm", ".pbm", ".pfm"])
def test_image_size_reads_every_supported_header(ext):
    gray = ext in (".pgm", ".pbm")
    image = np.zeros((37, 53) if gray else (37, 53, 3), np.float32 if ext == ".pfm" else np.uint8)
    ok, data = cv2.imencode(ext, image)
    assert ok
    found = image_size(data.tobytes())
    assert found is not None and found[1] == (53, 37)
    assert check_image(data.tobytes(), "x") == (53, 37)


def test_image_size_of_crafted_headers():
    _, jpeg = cv2.imencode(".jpg", np.zeros((8, 8, 3), np.uint8))
    data = bytearray(jpeg.tobytes())
    sof = data.index(b"\xff\xc0")
    data[sof + 5 : sof + 9] = struct.pack(">HH", 30000, 30000)
    with pytest.raises(InputError, match="30000x30000"):
        check_image(bytes(data), "x.jpg")
    _, bmp = cv2.imencode(".bmp", np.zeros((8, 8, 3), np.uint8))
    data = bytearray(bmp.tobytes())
    data[18:26] = struct.pack("<ii", 5000, -5000)  # top-down
    with pytest.raises(InputError, match="5000x5000"):
        check_image(bytes(data), "x.bmp")
    with pytest.raises(InputError, match="100000x1"):
        check_image(b"P5\n# comment\n100000 1\n255\n", "x.pgm")  # a side over the limit
    with pytest.raises(InputError, match="no image size"):
        check_image(b"\x89PNG\r\n\x1a\n", "x.png")
    with pytest.raises(InputError, match="empty"):
        check_image(b"P6 0 5 255 ", "x.ppm")
    with pytest.raises(InputError, match="not a supported image format"):
        check_image(b"GIF89a....", "x.gif")
    assert check_image(b"P6 4096 4096 255 ", "x.ppm") == (4096, 4096)
    assert MAX_IMAGE_PIXELS == 4096 * 4096


def test_read_bounded(tmp_path):
    path = tmp_path / "f"
    path.write_bytes(b"x" * 10)
    assert read_bounded(path, 10) == b"x" * 10
    with pytest.raises(InputError, match="over the limit of 9 bytes"):
        read_bounded(path, 9)
    with pytest.raises(InputError, match="a directory"):
        read_bounded(tmp_path, 10)
    with pytest.raises(InputError, match="No such file"):
        read_bounded(tmp_path / "missing", 10)


def test_one_line():
    assert one_line("a\nb\r\n\tc\x00d") == "a b c d"
    long = one_line("x" * 10**7)
    assert len(long) == 300 and long.endswith("...")


def test_camera_files_still_load_and_refuse_anchors(tmp_path):
    cam = CameraIntrinsics(640, 480, 500.0, 501.0, 320.0, 240.0, (0.1, -0.2, 0.0, 0.0, 0.01))
    for fmt, name in (("ros", "c.yaml"), ("opencv", "c.yml"), ("opencv", "c.xml")):
        save_camera_info(cam, tmp_path / name, fmt=fmt)  # type: ignore[arg-type]
        assert load_camera_info(tmp_path / name) == cam
    text = (tmp_path / "c.yaml").read_text()
    (tmp_path / "anchor.yaml").write_text(text.replace("image_width: 640", "image_width: &w 640"))
    with pytest.raises(ConfigError, match="anchors"):
        load_camera_info(tmp_path / "anchor.yaml")
    (tmp_path / "big.yaml").write_text(text + "#" * MAX_CONFIG_BYTES)
    with pytest.raises(ConfigError, match="over the limit"):
        load_camera_info(tmp_path / "big.yaml")


@pytest.mark.parametrize(
    "argv",
    [
        ["frame", "--v", "0", "--omega", "0", "--seq", "2**70", "-o", "x.png"],
        ["frame", "--v", "0", "--omega", "0", "--seq", "9" * 5000, "-o", "x.png"],
        ["run", "straight", "--robot", "nope"],
        ["run", "straight", "--seed", "one"],
        ["nope"],
        [],
    ],
)
def test_argument_errors_are_one_line(capsys, argv):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    _one_line(capsys.readouterr().err, "error", "--help")


def test_the_ros_nodes_key_loader_refuses_a_fifo_and_dev_zero_at_once(tmp_path):
    """The ROS nodes load keys with LinkKey.load: the same bounded read as the CLI."""
    from oisac.errors import ConfigError
    from oisac.link.auth import LinkKey

    fifo = tmp_path / "key.fifo"
    os.mkfifo(fifo)
    for path, words in ((fifo, "pipe"), (Path("/dev/zero"), "not a regular file"), (tmp_path, "folder")):
        with pytest.raises(ConfigError, match=words if words != "folder" else "not a regular file"):
            LinkKey.load(path)
