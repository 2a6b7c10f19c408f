"""``oisac frame``, ``decode``, ``link-bench``, ``demo`` and ``layout``: the link's commands.

Each takes the screen layout from ``--layout FILE`` (see :mod:`oisac.link.layout_file`), or the
mode's built-in one, and ``frame`` and ``decode`` print its ``layout_id``: both robots must show
the same one.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, TextIO

import cv2
import numpy as np

from oisac.cli.checks import MAX_SEED, LazyBar, check_int, output_dir, output_file, read_image
from oisac.errors import InputError, OisacError
from oisac.files import one_line
from oisac.link.auth import LinkKey
from oisac.link.layout import ScreenLayout
from oisac.link.layout_file import format_layout, save_layout
from oisac.link.packet import Mode, Packet
from oisac.link.receiver import Receiver, RxResult
from oisac.link.transmitter import FrameRenderer
from oisac.sensing.camera import CameraIntrinsics
from oisac.sensing.geometry import Mount, RelativePose
from oisac.sensing.pose import estimate_pose

__all__ = ["decode", "demo", "frame", "layout", "link_bench"]


def _points(arr: np.ndarray | None) -> list[list[float]] | None:
    return None if arr is None else [[round(float(u), 3), round(float(v), 3)] for u, v in arr]


def frame(
    v: float,
    omega: float,
    seq: int,
    mode: str,
    output: Path,
    out: TextIO | None = None,
    key: LinkKey | None = None,
    layout: ScreenLayout | None = None,
) -> int:
    """Write the screen frame for one packet and print its geometry as JSON.

    Args:
        v: Leader linear velocity, m/s.
        omega: Leader angular velocity, rad/s.
        seq: Sequence number (0..4095; not sent in paper mode).
        mode: ``paper`` or ``default``.
        output: PNG file to write.
        out: Stream for the JSON line.
        key: Shared key: the frame is authenticated and ``seq`` is its counter.
        layout: Screen layout (None: the mode's built-in one); its id is printed.

    Returns:
        0 on success.
    """
    out = out or sys.stdout
    link_mode = Mode.parse(mode)
    if key is not None:
        check_int(seq, "with a key, --seq (the 64-bit frame counter)", 0, 2**64 - 2)
    if output.suffix.lower() != ".png":
        raise OisacError(f"output must be a .png file (lossless), got {output}")
    output_file(output, "-o/--output")
    renderer = FrameRenderer(layout, mode=link_mode, key=key, counter=max(seq, 0))
    packet = Packet(v=v, omega=omega, seq=seq if link_mode is Mode.DEFAULT else None)
    image = renderer.render(packet)
    try:
        ok = cv2.imwrite(str(output), image)
    except cv2.error as err:
        raise OisacError(f"cannot write {output}: {err}") from None
    if not ok:
        raise OisacError(f"cannot write {output}")
    lay = renderer.layout
    record = {
        "file": str(output),
        "mode": link_mode.value,
        "layout_id": lay.layout_id,
        "screen_px": [lay.width_px, lay.height_px],
        "screen_m": [lay.width_m, lay.height_m],
        "points_px": _points(lay.marker_centres_px),
        "packet": packet.as_dict(),
    }
    print(json.dumps(record), file=out)
    return 0


def _result_record(name: str, result: RxResult, pose: RelativePose | None, layout_id: str) -> dict[str, Any]:
    return {
        "file": name,
        "layout_id": layout_id,
        "status": result.status,
        "points": _points(result.points),
        "packet": None if result.packet is None else result.packet.as_json(),
        "pose": None if pose is None else {"x": pose.x, "y": pose.y, "gamma": pose.gamma},
        "reason": result.reason,
        "tracked": result.tracked,
        "timings_ms": {k: round(v * 1e3, 3) for k, v in result.timings.items()},
    }


def _error_record(name: str, message: str, layout_id: str) -> str:
    return json.dumps(
        {
            "file": name,
            "layout_id": layout_id,
            "status": "error",
            "message": message,
            "points": None,
            "packet": None,
            "pose": None,
        }
    )


def decode(
    images: Sequence[Path],
    mode: str,
    camera: Path | None,
    out: TextIO | None = None,
    key: LinkKey | None = None,
    layout: ScreenLayout | None = None,
) -> int:
    """Decode image files in order, as frames of one video, one JSON line each.

    Each image must be a PNG, JPEG, BMP, TIFF, WebP or PNM file of at most 64 MiB and
    4096 x 4096 pixels (checked from its header before decoding); a file that is not gets an
    ``error`` line, and a one-line message on stderr.

    Args:
        images: Image files.
        mode: ``paper`` or ``default``.
        camera: Optional OpenCV or ROS camera_info YAML file.
        out: Stream for the JSON lines.
        key: Shared key: only authenticated, fresh packets are accepted.
        layout: Screen layout (None: the mode's built-in one); in default mode a frame shown
            with another layout is refused (``bad_packet``). Every line gives its ``layout_id``.

    Returns:
        0 if every file was read, 1 if some could not be.
    """
    out = out or sys.stdout
    intrinsics = None
    if camera is not None:
        from oisac.sensing.camera import load_camera_info

        intrinsics = load_camera_info(camera)
    receiver = Receiver(layout, mode=mode, intrinsics=intrinsics, key=key)
    cam = intrinsics or CameraIntrinsics.default()
    paper = receiver.mode is Mode.PAPER
    code = 0
    lay = receiver.layout
    warned = False
    for path in images:
        try:
            image = read_image(path)
            result = receiver.receive(image)
        except OisacError as err:
            why = one_line(str(err))
            print(_error_record(str(path), why, lay.layout_id), file=out)
            named = why if str(path) in why else f"{path}: {why}"
            print(f"oisac: decode: {one_line(named)}", file=sys.stderr)
            code = 1
            continue
        pose = None
        # a screen frame itself (`oisac frame`'s output) has no camera, so no pose to speak of
        screen_frame = camera is None and tuple(image.shape[:2]) == (lay.height_px, lay.width_px)
        if result.points is not None and not screen_frame:
            ideal = cam.undistort_points(result.points)
            est = estimate_pose(ideal, cam, lay, Mount(), method="paper" if paper else "planar")
            pose = None if est is None else est.pose
        record = _result_record(str(path), result, pose, lay.layout_id)
        if screen_frame:
            record["note"] = note = "a screen frame, not a camera image: no pose"
            if not warned:
                print(f"oisac: decode: {path} is {note}", file=sys.stderr)
                warned = True
        print(json.dumps(record), file=out)
    return code


def link_bench(
    frames: int,
    out_dir: Path,
    seed: int,
    workers: int,
    distances: Sequence[float] | None = None,
    angles: Sequence[float] | None = None,
    out: TextIO | None = None,
    camera_preset: str = "standard",
    scheduler: str | None = None,
    resume: bool = False,
    layout: ScreenLayout | None = None,
) -> int:
    """Measure the link tables and write ``link_bench.json``, ``link_bench.png``, ``link_bench.md``.

    The points run on the sweep engine (``scheduler``: a running Dask cluster's, default
    ``$DASK_SCHEDULER_ADDRESS``; else ``workers`` local processes), each kept in
    ``out_dir/sweep-store/link-bench`` as it finishes; ``resume`` loads those instead of measuring
    them. ``layout``: the default mode's screen layout (None: the built-in one); the paper mode
    keeps the paper's layout, its baseline.

    Returns:
        0 on success, 130 if interrupted (points finished so far are kept).

    Raises:
        InputError: A bad argument or an unreachable scheduler (before anything is measured).
    """
    out = out or sys.stdout
    from oisac.experiments import link_bench as lb
    from oisac.experiments.sweep import STORE_DIR, ResultStore, Sweep
    from oisac.sim.presets import preset

    check_int(frames, "--frames", 1)
    check_int(seed, "--seed", 0, MAX_SEED)
    check_int(workers, "--workers", 1, 1024)
    cam_preset = preset(camera_preset)
    dist = tuple(distances) if distances else lb.DEFAULT_DISTANCES
    ang = tuple(angles) if angles else lb.DEFAULT_ANGLES
    n_points = len(lb.check_points(frames, dist, ang, ("paper", "default")))
    engine = Sweep.from_args(workers, scheduler)
    output_dir(out_dir)
    json_path = out_dir / "link_bench.json"
    with engine, LazyBar(total=n_points, unit="point", desc="link-bench") as bar:
        print(engine.describe(), file=sys.stderr)
        store = ResultStore(out_dir / STORE_DIR / "link-bench", resume=resume)
        try:
            points = lb.run_link_bench(
                frames,
                dist,
                ang,
                seed=seed,
                workers=engine,
                json_path=json_path,
                progress=lambda _frames: bar.update(1),
                camera_preset=cam_preset,
                store=store,
                layout=layout,
            )
        except KeyboardInterrupt:
            bar.close()
            kept = len(store)
            print(
                f"interrupted; {kept} finished point{'s' * (kept != 1)} kept in {store.directory} "
                "(--resume goes on from there)",
                file=sys.stderr,
            )
            return 130
    table = lb.format_table(points)
    if layout is not None:
        table = f"Default mode's layout: id {layout.layout_id}\n\n{table}"
    (out_dir / "link_bench.md").write_text(table)
    lb.plot_link_bench(points, out_dir / "link_bench.png")
    print(table, file=out)
    print(f"wrote {json_path}, {out_dir / 'link_bench.png'}, {out_dir / 'link_bench.md'}", file=out)
    return 0


def demo(
    out_dir: Path,
    frames: int,
    seed: int,
    workers: int,
    out: TextIO | None = None,
    scheduler: str | None = None,
) -> int:
    """A quick look: one frame through camera model and receiver per mode, then a 6-point link table."""
    out = out or sys.stdout
    from oisac.sensing.geometry import RelativePose
    from oisac.sim.camera_model import CameraEffects, CameraModel

    check_int(frames, "--frames", 1)
    check_int(seed, "--seed", 0, MAX_SEED)
    check_int(workers, "--workers", 1, 1024)
    output_dir(out_dir)
    rng = np.random.default_rng(seed)
    for mode in ("paper", "default"):
        renderer = FrameRenderer(mode=mode)
        sent = Packet(v=0.25, omega=-0.05, seq=42 if mode == "default" else None)
        screen = renderer.render(sent)
        shot = CameraModel(rng, layout=renderer.layout).capture(
            screen, RelativePose.from_screen_distance(1.2, math.radians(20)), CameraEffects()
        )
        cv2.imwrite(str(out_dir / f"demo_{mode}_screen.png"), screen)
        cv2.imwrite(str(out_dir / f"demo_{mode}_camera.png"), shot.image)
        result = Receiver(mode=mode).receive(shot.image)
        err = None if result.points is None else float(np.abs(result.points - shot.points).max())
        got = None if result.packet is None else _rounded(result.packet.as_dict())
        print(
            f"[{mode}] sent {sent.as_dict()} at 1.2 m, 20 deg -> {result.status} {got}; "
            f"point error {err if err is None else round(err, 3)} px; "
            f"{result.timings['total'] * 1e3:.2f} ms",
            file=out,
        )
    # a quick table: three distances and two view angles (`oisac link-bench` measures them all)
    return link_bench(
        frames, out_dir, seed, workers, (0.5, 1.0, 2.0), (0.0, 40.0), out=out, scheduler=scheduler
    )


def _rounded(values: dict[str, Any]) -> dict[str, Any]:
    """A packet's values as printed: floats to 4 decimals."""
    return {k: round(v, 4) if isinstance(v, float) else v for k, v in values.items()}


def layout(mode: str, output: Path | None, check: Path | None = None, out: TextIO | None = None) -> int:
    """Write a mode's built-in layout as a layout file, or check a layout file and print its id.

    Args:
        mode: ``default`` or ``paper``: whose built-in layout to write.
        output: The TOML file to write; None: print it.
        check: A layout file to read and check instead (its id is printed as JSON).
        out: Stream for what is printed.

    Returns:
        0 on success.

    Raises:
        InputError: ``check`` with ``output``, or an output that cannot be written.
        ConfigError: ``check`` is not a valid layout file.
    """
    out = out or sys.stdout
    if check is not None:
        if output is not None:
            raise InputError("layout: --check reads a file, -o/--output writes one: not both")
        from oisac.link.layout_file import load_layout

        found = load_layout(check)
        print(json.dumps({"file": str(check), "layout_id": found.layout_id}), file=out)
        return 0
    link_mode = Mode.parse(mode)
    lay = ScreenLayout.for_mode(link_mode)
    title = f"the {link_mode.value} mode's built-in layout (oisac layout --mode {link_mode.value})"
    if output is None:
        print(format_layout(lay, title), end="", file=out)
        return 0
    output_file(output, "-o/--output")
    save_layout(lay, output, title)
    print(f"wrote {output}: {title}, layout id {lay.layout_id}", file=out)
    return 0
