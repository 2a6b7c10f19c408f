"""Run logs for tools: the MCAP file of `oisac run` and the ROS 1 / ROS 2 bags of `export-bag`,
read back with independent readers (mcap's reader, rosbags' typestore built from the file's own
schemas, rosbags' AnyReader)."""

import csv
import io
import json
import math
from collections import Counter, defaultdict
from pathlib import Path

import cv2
import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from oisac.cli.main import main
from oisac.cli.run import run

SCENARIO = (
    'name = "t"\nduration = 2.0\ns0 = [1.0, 0.0, 0.0]\n'
    "[[segment]]\nduration = 2.0\nv = 0.2\nomega = 0.0\ns_bar = [0.75, 0.0, 0.0]\n"
)
ROW_TOPICS = [
    "/tf",
    "/leader/pose",
    "/follower/pose",
    "/follower/cmd_vel",
    "/leader/velocity",
    "/leader/velocity_received",
    "/follower/leader_velocity",
    "/formation_error",
    "/follower/status",
    "/diagnostics",
]
FRAME_TOPICS = ["/camera/image/compressed", "/link/packet"]
SEP = "=" * 80 + "\n"


def _g(v: float) -> str:
    return f"{v:.6g}"  # the CSV log's format


def _read_mcap(path: Path):
    """Every message of the file, deserialised with types built from the file's own schemas."""
    store = get_typestore(Stores.EMPTY)
    out = defaultdict(list)
    with path.open("rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None  # the file was finished (footer, summary, index)
        types = {}
        for schema in summary.schemas.values():
            assert schema.encoding == "ros1msg"
            first, *deps = schema.data.decode().split(SEP)
            types.update(get_types_from_msg(first, schema.name.replace("/", "/msg/")))
            for dep in deps:
                head, _, body = dep.partition("\n")
                types.update(get_types_from_msg(body, head.removeprefix("MSG: ").replace("/", "/msg/")))
        store.register(types)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        last = -1
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            assert channel.message_encoding == "ros1"
            assert message.log_time >= last  # written in time order, as the run went
            last = message.log_time
            msg = store.deserialize_ros1(message.data, schema.name.replace("/", "/msg/"))
            out[channel.topic].append((message.log_time, msg))
        topics = {c.topic for c in summary.channels.values()}
    return topics, out, meta


def _stamp(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


@pytest.fixture(scope="module")
def ran(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    scen = out / "s.toml"
    scen.write_text(SCENARIO)
    assert run(str(scen), "oisac", out, out=io.StringIO()) == 0
    rows = list(csv.DictReader((out / "t_oisac.csv").open()))
    frames = list(csv.DictReader((out / "t_oisac_frames.csv").open()))
    return out, rows, frames


def test_run_writes_an_mcap_with_every_topic_and_the_csvs_values(ran):
    out, rows, frames = ran
    topics, msgs, meta = _read_mcap(out / "t_oisac.mcap")
    assert topics == set(ROW_TOPICS + FRAME_TOPICS)
    assert meta["oisac"]["scenario"] == "t" and meta["oisac"]["follower"] == "oisac"
    with_packet = [r for r in rows if r["v_rx"] != "nan"]
    assert 0 < len(with_packet) < len(rows) == 21
    for topic in ROW_TOPICS:
        want = with_packet if topic == "/leader/velocity_received" else rows
        assert len(msgs[topic]) == len(want), topic
        for (ns, msg), row in zip(msgs[topic], want, strict=True):
            assert _g(ns / 1e9) == row["t"], topic
            if hasattr(msg, "header"):
                assert _stamp(msg) == ns
    for topic in FRAME_TOPICS:
        assert len(msgs[topic]) == len(frames) > 0, topic
        assert [_g(ns / 1e9) for ns, _ in msgs[topic]] == [f["t"] for f in frames]

    cmd = [m.twist for _, m in msgs["/follower/cmd_vel"]]
    assert [_g(c.linear.x) for c in cmd] == [r["v_f"] for r in rows]
    assert [_g(c.angular.z) for c in cmd] == [r["omega_f"] for r in rows]
    assert [_g(m.twist.linear.x) for _, m in msgs["/leader/velocity"]] == [r["v_l"] for r in rows]
    rx = [m.twist for _, m in msgs["/leader/velocity_received"]]
    assert [(_g(t.linear.x), _g(t.angular.z)) for t in rx] == [
        (r["v_rx"], r["omega_rx"]) for r in with_packet
    ]
    est = [m.twist.linear.x for _, m in msgs["/follower/leader_velocity"]]
    assert [_g(v) for v in est] == [r["v_hat"] for r in rows]
    for name in ("eps_x", "eps_y", "eps_gamma", "x_meas", "distance"):
        assert [_g(getattr(m, name)) for _, m in msgs["/formation_error"]] == [r[name] for r in rows]
    for name in ("trusted", "markers", "packet", "visible", "fault"):
        assert [getattr(m, name) for _, m in msgs["/follower/status"]] == [r[name] == "1" for r in rows]
    for who in ("leader", "follower"):
        poses = [m.pose for _, m in msgs[f"/{who}/pose"]]
        assert all(m.header.frame_id == "world" for _, m in msgs[f"/{who}/pose"])
        assert [_g(p.position.x) for p in poses] == [r[f"{who}_x"] for r in rows]
        assert [_g(p.position.y) for p in poses] == [r[f"{who}_y"] for r in rows]
        yaw = [2 * math.atan2(p.orientation.z, p.orientation.w) for p in poses]
        assert yaw == pytest.approx([float(r[f"{who}_theta"]) for r in rows], abs=1e-5)
    tf = [m.transforms for _, m in msgs["/tf"]]
    assert all([t.child_frame_id for t in ts] == ["leader", "follower"] for ts in tf)
    assert [_g(ts[1].transform.translation.x) for ts in tf] == [r["follower_x"] for r in rows]
    levels = [m.status[0].level for _, m in msgs["/diagnostics"]]
    assert set(levels) <= {0, 1, 2} and len(levels) == len(rows)
    packets = [m for _, m in msgs["/link/packet"]]
    assert [p.ok for p in packets] == [f["ok"] == "1" for f in frames]
    assert [p.markers_found for p in packets] == [f["found"] == "1" for f in frames]
    assert all(len(p.points) == (8 if p.markers_found else 0) for p in packets)
    assert all(p.seq >= 0 and abs(p.v) <= 0.5 for p in packets if p.ok)
    image = msgs["/camera/image/compressed"][-1][1]
    assert image.format == "jpeg"
    assert cv2.imdecode(np.asarray(image.data), cv2.IMREAD_COLOR).shape == (480, 640, 3)


def test_mcap_values_round_trip_exactly(tmp_path):
    from oisac.logs import McapLog
    from oisac.sim.runner import RunLog, simulate
    from oisac.sim.scenario import load_scenario

    (tmp_path / "s.toml").write_text(SCENARIO)
    sc = load_scenario(str(tmp_path / "s.toml"))
    log = RunLog(sc, "oisac")
    results = []
    with McapLog(tmp_path / "x.mcap") as mcap:

        def hook(t, image, result):
            mcap.add_rows(log.rows)
            mcap.add_frame(t, image, result, log.frames[-1])
            results.append((t, result))

        simulate(sc, "oisac", frame_hook=hook, log=log)
        mcap.add_rows(log.rows)
    _, msgs, _ = _read_mcap(tmp_path / "x.mcap")

    def same(a, b):
        return (math.isnan(a) and math.isnan(b)) or a == b

    fields = {
        "/formation_error": ("eps_x", "eps_y", "eps_gamma", "x", "y", "gamma", "x_bar", "x_meas", "distance"),
        "/follower/status": ("v_f_target", "omega_f_target", "v_l_cmd", "omega_l_cmd"),
    }
    for topic, names in fields.items():
        for (ns, m), row in zip(msgs[topic], log.rows, strict=True):
            assert ns == round(row["t"] * 1e9)
            assert all(same(getattr(m, n), float(row[n])) for n in names), (topic, row["t"])
    pairs = zip(msgs["/follower/cmd_vel"], log.rows, strict=True)
    assert all((m.twist.linear.x, m.twist.angular.z) == (r["v_f"], r["omega_f"]) for (_, m), r in pairs)
    pairs = zip(msgs["/leader/pose"], log.rows, strict=True)
    assert all(m.pose.position.x == r["leader_x"] for (_, m), r in pairs)
    assert len(msgs["/link/packet"]) == len(results) == len(log.frames)
    for (ns, m), (t, result) in zip(msgs["/link/packet"], results, strict=True):
        assert ns == round(t * 1e9) and m.status == result.status
        if result.packet is not None:
            assert (m.v, m.omega, m.seq) == (result.packet.v, result.packet.omega, result.packet.seq)
            assert (m.accel_v, m.accel_omega) == tuple(result.packet.accel)
        if result.points is not None:
            assert list(m.points) == list(np.asarray(result.points, dtype=float).ravel())


def _layout_paths(doc):
    for panel in doc["configById"].values():
        for series in panel.get("paths", []):
            yield series["value"]
        for key in ("topicPath", "topicToRender"):
            if key in panel:
                yield panel[key]
        if "imageMode" in panel:
            yield panel["imageMode"]["imageTopic"]
        yield from panel.get("topics", {})


def test_the_foxglove_layout_shows_topics_and_fields_the_mcap_has(ran):
    from oisac.logs.layout import layout_file

    doc = json.loads(layout_file().read_text())
    kinds = {key.split("!")[0] for key in doc["configById"]}
    assert {"Image", "Plot", "3D"} <= kinds
    _, msgs, _ = _read_mcap(ran[0] / "t_oisac.mcap")
    paths = list(_layout_paths(doc))
    assert "/formation_error.eps_x" in paths and "/follower/cmd_vel.twist.linear.x" in paths
    for path in paths:
        topic = next(t for t in msgs if path == t or path.startswith(t + "."))
        value = msgs[topic][0][1]
        for name in path.removeprefix(topic).split(".")[1:]:
            value = getattr(value, name)
        assert not isinstance(value, str | bytes) or path == topic


def test_an_interrupted_run_keeps_its_mcap(tmp_path, monkeypatch):
    import oisac.sim.runner as runner

    real = runner.simulate

    def interrupted(*args, frame_hook, **kwargs):
        seen = []

        def hook(t, image, result):
            frame_hook(t, image, result)
            seen.append(t)
            if len(seen) == 8:
                raise KeyboardInterrupt

        return real(*args, frame_hook=hook, **kwargs)

    monkeypatch.setattr(runner, "simulate", interrupted)
    (tmp_path / "s.toml").write_text(SCENARIO)
    assert run(str(tmp_path / "s.toml"), "oisac", tmp_path, out=io.StringIO()) == 130
    rows = list(csv.DictReader((tmp_path / "t_oisac.csv").open()))
    topics, msgs, _ = _read_mcap(tmp_path / "t_oisac.mcap")
    assert topics == set(ROW_TOPICS + FRAME_TOPICS)
    assert 0 < len(rows) < 21 and len(msgs["/follower/cmd_vel"]) == len(rows)
    assert len(msgs["/camera/image/compressed"]) == 8


def _read_bag(path: Path, store: Stores):
    out = defaultdict(list)
    with AnyReader([path], default_typestore=get_typestore(store)) as reader:
        topics = set(reader.topics)
        for conn, ns, raw in reader.messages():
            out[conn.topic].append((ns, reader.deserialize(raw, conn.msgtype)))
    return topics, out


@pytest.mark.parametrize("kind", ["ros1", "ros2-sqlite3", "ros2-mcap"])
def test_export_bag_reads_back_with_anyreader(ran, tmp_path, kind):
    out, rows, _ = ran
    bag = tmp_path / ("b.bag" if kind == "ros1" else "b")
    extra = [] if kind == "ros1" else ["--ros2", "--storage", kind.removeprefix("ros2-")]
    assert main(["export-bag", str(out / "t_oisac.csv"), str(bag), *extra]) == 0
    topics, msgs = _read_bag(bag, Stores.ROS1_NOETIC if kind == "ros1" else Stores.ROS2_JAZZY)
    assert {"/truth/relative_pose", "/mobile_base/commands/velocity", "/leader/velocity"} <= topics
    assert {"/truth/leader_pose", "/truth/follower_pose", "/leader/velocity_received"} <= topics
    assert [m.x for _, m in msgs["/truth/relative_pose"]] == [float(r["x"]) for r in rows]
    assert [ns for ns, _ in msgs["/truth/relative_pose"]] == [round(float(r["t"]) * 1e9) for r in rows]
    cmds = [(m.linear.x, m.angular.z) for _, m in msgs["/mobile_base/commands/velocity"]]
    assert cmds == [(float(r["v_f"]), float(r["omega_f"])) for r in rows]
    assert [m.theta for _, m in msgs["/truth/follower_pose"]] == [float(r["follower_theta"]) for r in rows]
    rx = [m.twist.linear.x for _, m in msgs["/leader/velocity_received"]]
    assert rx == [float(r["v_rx"]) for r in rows if r["v_rx"] != "nan"]
    meas = [r for r in rows if r["x_meas"] != "nan"]
    assert [m.y for _, m in msgs["/follower/pose"]] == [float(r["y_meas"]) for r in meas]
    counts = Counter({t: len(v) for t, v in msgs.items()})
    assert counts["/truth/formation_error"] == counts["/leader/velocity"] == len(rows)


def test_export_bag_bad_input_is_one_line(ran, tmp_path, capsys):
    out = ran[0]
    cases = [
        (tmp_path / "missing.csv", None),
        (tmp_path / "empty.csv", ""),
        (tmp_path / "few.csv", "t,x\n0,1\n"),
        (tmp_path / "text.csv", (out / "t_oisac.csv").read_text().replace("\n0,", "\nzero,", 1)),
        (tmp_path / "short.csv", (out / "t_oisac.csv").read_text().rsplit(",", 3)[0] + "\n"),
        (tmp_path / "binary.csv", b"\xff\xfe\x00garbage"),
    ]
    for path, text in cases:
        if isinstance(text, bytes):
            path.write_bytes(text)
        elif text is not None:
            path.write_text(text)
        assert main(["export-bag", str(path), str(tmp_path / "o.bag")]) == 2, path.name
        err = capsys.readouterr().err
        assert err.startswith("oisac: error:") and err.count("\n") == 1, err
    assert not (tmp_path / "o.bag").exists()
    (tmp_path / "taken").mkdir()
    assert main(["export-bag", str(out / "t_oisac.csv"), str(tmp_path / "taken"), "--ros2"]) == 2
    assert main(["export-bag", str(out / "t_oisac.csv")]) == 2
    assert main(["export-bag", str(out / "t_oisac.csv"), "x.bag", "--storage", "mcap"]) == 2
    assert not list(tmp_path.glob(".o.bag*"))  # no temporary left
