import io
import json
import math

import cv2
import numpy as np
import pytest

from oisac.cli.main import decode, frame, main
from oisac.sensing.camera import CameraIntrinsics, save_camera_info
from oisac.sensing.geometry import RelativePose
from oisac.sim.camera_model import CameraEffects, CameraModel


def test_frame_writes_png_and_prints_geometry(tmp_path):
    out = io.StringIO()
    path = tmp_path / "f.png"
    assert frame(0.3, -0.1, 7, "default", path, out) == 0
    rec = json.loads(out.getvalue())
    assert rec["screen_px"] == [1920, 1080]
    assert rec["screen_m"] == [0.3442, 0.1936]
    pts = np.array(rec["points_px"])
    assert pts.shape == (4, 2)
    # the default layout: L1 = 0.2474 m, L2 = 0.10756 m
    assert math.isclose((pts[1, 0] - pts[0, 0]) * 0.3442 / 1920, 0.2474, rel_tol=1e-4)
    assert math.isclose((pts[2, 1] - pts[0, 1]) * 0.1936 / 1080, 0.10756, rel_tol=1e-4)
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert img.shape == (1080, 1920) and img.dtype == np.uint8


def test_frame_rejects_bad_arguments(tmp_path, capsys):
    assert main(["frame", "--v", "0.9", "--omega", "0", "-o", str(tmp_path / "x.png")]) == 2
    assert "outside" in capsys.readouterr().err
    assert main(["frame", "--v", "0.1", "--omega", "0", "--seq", "5000", "-o", str(tmp_path / "x.png")]) == 2
    assert main(["frame", "--v", "0.1", "--omega", "0", "-o", str(tmp_path / "x.jpg")]) == 2
    assert main(["frame", "--v", "0.1", "--omega", "0", "-o", str(tmp_path / "nodir" / "x.png")]) == 2


def _shots(tmp_path, mode, n=3):
    rng = np.random.default_rng(5)
    files = []
    from oisac.link.packet import Packet
    from oisac.link.transmitter import FrameRenderer

    r = FrameRenderer(mode=mode)
    cam = CameraModel(rng, layout=r.layout)
    for k in range(n):
        screen = r.render(Packet(0.1 * k, -0.05, k if mode == "default" else None))
        shot = cam.capture(screen, RelativePose.from_screen_distance(1.0, math.radians(10)), CameraEffects())
        p = tmp_path / f"cam{k}.png"
        cv2.imwrite(str(p), shot.image)
        files.append((p, shot))
    return files


@pytest.mark.parametrize("mode", ["default", "paper"])
def test_decode_prints_one_line_per_image_with_errors_in_place(tmp_path, mode):
    shots = _shots(tmp_path, mode)
    bad = tmp_path / "notimage.png"
    bad.write_bytes(b"this is not a png")
    files = [shots[0][0], bad, tmp_path / "missing.png", shots[1][0], shots[2][0]]
    out = io.StringIO()
    assert decode(files, mode, None, out) == 1
    lines = [json.loads(line) for line in out.getvalue().splitlines()]
    assert [rec["status"] for rec in lines] == ["ok", "error", "error", "ok", "ok"]
    assert lines[1]["message"] == "not a readable image" and lines[2]["message"] == "no such file"
    assert lines[1]["pose"] is None
    assert lines[3]["tracked"] is True  # one stateful receiver across the images
    for rec, (_, shot), k in zip([lines[0], lines[3], lines[4]], shots, range(3), strict=True):
        assert np.abs(np.array(rec["points"]) - shot.points).max() < 1.0
        # pose from the mode's estimator, against the pose the images were rendered at
        truth = RelativePose.from_screen_distance(1.0, math.radians(10))
        assert abs(rec["pose"]["x"] - truth.x) < 0.02 and abs(rec["pose"]["y"] - truth.y) < 0.02
        assert abs(rec["pose"]["gamma"] - truth.gamma) < (0.05 if mode == "paper" else 0.01)
        assert abs(rec["packet"]["v"] - 0.1 * k) < 0.6 / 255
        assert rec["packet"]["seq"] == (k if mode == "default" else None)


def test_decode_with_camera_file(tmp_path):
    shots = _shots(tmp_path, "default", 1)
    cam = tmp_path / "cam.yaml"
    save_camera_info(CameraIntrinsics.default(), cam)
    out = io.StringIO()
    assert decode([shots[0][0]], "default", cam, out) == 0
    assert json.loads(out.getvalue())["status"] == "ok"
    broken = tmp_path / "broken.yaml"
    broken.write_text("camera_matrix: [1, 2\n")
    assert main(["decode", str(shots[0][0]), "--camera", str(broken)]) == 2


def test_run_keeps_dotted_names_per_follower_and_prints_the_braking_distance(tmp_path):
    from oisac.cli.run import run
    from oisac.experiments import ekf_tuning as et

    lines = {}
    for follower in ("oisac", "paper", "ekf"):
        out = io.StringIO()
        assert run("braking_v0.3", follower, tmp_path, seed=1000, out=out) == 0
        lines[follower] = json.loads(out.getvalue())  # valid JSON (no NaN)
        assert (tmp_path / f"braking_v0.3_{follower}.csv").exists()
        assert (tmp_path / f"braking_v0.3_{follower}_frames.csv").exists()
        assert json.loads((tmp_path / f"braking_v0.3_{follower}.json").read_text()) == lines[follower]
    assert len(list(tmp_path.glob("braking_v0.3_*.csv"))) == 6  # the dotted names are there ...
    assert not (tmp_path / "braking_v0.csv").exists()  # ... and not cut at the dot
    for follower, info in lines.items():
        assert info["follower"] == follower and info["robot"] == "turtlebot2"
        d = info["headline"]["braking_distance_m"]
        assert d is not None and 0.0 <= d < 0.5
    # the EKF ran with the tuned settings, read from the package's file
    assert lines["ekf"]["ekf_settings"]["q_v"] == et.tuned_ekf().q_v
    assert lines["ekf"]["ekf_settings"]["r_xy"] == et.tuned_ekf().r_xy
    assert "ekf_settings" not in lines["oisac"]


def test_run_takes_a_planned_or_an_unannounced_stop(tmp_path, capsys):
    got = {}
    for stop in ("planned", "unannounced"):
        argv = ["run", "braking_v0.3", "--stop", stop, "--seed", "1001", "--out", str(tmp_path)]
        assert main(argv) == 0
        got[stop] = json.loads(capsys.readouterr().out)["headline"]["braking_distance_m"]
    assert (tmp_path / "braking_v0.3_oisac.csv").exists()
    assert (tmp_path / "braking_v0.3_unannounced_oisac.csv").exists()  # neither overwrites the other
    assert got["planned"] < 0.5 * got["unannounced"]  # the planned stop: braking with the leader
    with pytest.raises(SystemExit):
        main(["run", "braking_v0.3", "--stop", "sudden", "--out", str(tmp_path)])


def test_run_with_the_ideal_robot_and_bad_arguments(tmp_path, capsys):
    assert main(["run", "straight", "--robot", "ideal", "--out", str(tmp_path), "--seed", "2"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["robot"] == "ideal" and "braking_distance_m" not in info["headline"]
    assert set(info["headline"]) == {"eps_x_max_abs", "eps_y_max_abs", "eps_gamma_max_abs"}
    assert main(["run", "braking_v0.9", "--out", str(tmp_path)]) == 2
    with pytest.raises(SystemExit):
        main(["run", "straight", "--robot", "nope", "--out", str(tmp_path)])
