"""Authenticated packets: truncated HMAC-SHA-256 with a rebuilt freshness counter."""

from __future__ import annotations

import math

import numpy as np
import pytest

from oisac.errors import ConfigError, DecodeError, InputError
from oisac.link.auth import FreshnessVerifier, LinkKey
from oisac.link.codec import decode_default, encode_default
from oisac.link.packet import Packet, VelocityLimits
from oisac.link.receiver import MAX_KEYED_SCREENS, Receiver
from oisac.link.transmitter import FrameRenderer
from oisac.sensing.geometry import RelativePose
from oisac.sim.camera_model import CameraEffects, CameraModel

LIM = VelocityLimits()
KEY = LinkKey(bytes(range(32)))
OTHER = LinkKey(bytes(range(1, 33)))
CLEAN = CameraEffects(defocus_sigma_px=0.4, noise_sigma=0.0, jpeg_quality=None)


def test_round_trip_and_counter_rebuilt_across_wraps():
    ver = FreshnessVerifier(KEY)
    for counter in (5, 6, 4095, 4096, 4100, 9000):  # the low 12 bits wrap at 4096
        bits = encode_default(Packet(0.2, -0.1, 0), LIM, KEY, counter)
        got = decode_default(bits, None, LIM, ver)
        assert got.seq == counter % 4096 and ver.last == counter
        assert abs(got.v - 0.2) <= 0.6 / 1023 + 1e-9


def test_replay_and_old_counters_are_rejected():
    ver = FreshnessVerifier(KEY)
    frames = [encode_default(Packet(0.1, 0.0, 0), LIM, KEY, c) for c in range(10, 14)]
    for bits in frames:
        decode_default(bits, None, LIM, ver)
    for bits in frames:  # a recording played back
        with pytest.raises(DecodeError, match=r"replayed|authentication"):
            decode_default(bits, None, LIM, ver)
    assert ver.last == 13


def test_wrong_key_unauthenticated_and_keyless_are_rejected():
    ver = FreshnessVerifier(KEY)
    with pytest.raises(DecodeError, match="authentication failed"):
        decode_default(encode_default(Packet(0.1, 0.0, 0), LIM, OTHER, 1), None, LIM, ver)
    with pytest.raises(DecodeError, match="unauthenticated"):
        decode_default(encode_default(Packet(0.1, 0.0, 1), LIM), None, LIM, ver)
    with pytest.raises(DecodeError, match="no key"):
        decode_default(encode_default(Packet(0.1, 0.0, 0), LIM, KEY, 1), None, LIM)


def test_no_forged_payload_passes_the_mac():
    # forged payloads with the auth flag, random velocities, sequence numbers and tags
    rng = np.random.default_rng(12)
    ver = FreshnessVerifier(KEY, last=1000)
    accepted = 0
    for _ in range(100_000):
        payload = (
            bytes([0b01100000 | int(rng.integers(16))]) + rng.integers(0, 256, 4, dtype=np.uint8).tobytes()
        )
        tag = rng.integers(0, 256, 3, dtype=np.uint8).tobytes()
        try:
            ver.verify(payload, tag, int(rng.integers(4096)))
            accepted += 1
        except DecodeError:
            pass
    assert accepted == 0  # expected 100000 * 3 * 2^-24 = 0.018
    assert ver.last == 1000


def test_keys_from_file_and_env_never_show_the_secret(tmp_path, monkeypatch):
    hexkey = bytes(range(16, 48)).hex()
    p = tmp_path / "key"
    p.write_text(hexkey + "\n")
    key = LinkKey.from_file(p)
    assert key.secret == bytes(range(16, 48))
    assert hexkey not in repr(key) and "16" not in repr(key)
    monkeypatch.setenv("OISAC_KEY", hexkey)
    assert LinkKey.from_env() == key
    monkeypatch.delenv("OISAC_KEY")
    assert LinkKey.from_env() is None
    p.write_text("abcdef12")
    with pytest.raises(ConfigError, match="at least 16 bytes") as err:
        LinkKey.from_file(p)
    assert "abcdef12" not in str(err.value)
    with pytest.raises(ConfigError, match="cannot read key file"):
        LinkKey.from_file(tmp_path / "missing")
    with pytest.raises(InputError):
        FrameRenderer(mode="paper", key=KEY)


def test_only_random_keys_are_accepted_and_passphrases_go_through_scrypt(tmp_path):
    import base64

    with pytest.raises(ConfigError, match="hex or 'base64:"):
        LinkKey.parse("correct horse battery staple", "k")  # a text key: refused, not used raw
    with pytest.raises(ConfigError, match="even number of digits"):
        LinkKey.parse("0" * 33, "k")  # 33 hex digits used to become a text key silently
    raw = bytes(range(100, 132))
    assert LinkKey.parse("base64:" + base64.b64encode(raw).decode(), "k").secret == raw
    with pytest.raises(ConfigError, match="not valid base64"):
        LinkKey.parse("base64:@@@@", "k")
    a, b = LinkKey.from_passphrase("correct horse"), LinkKey.from_passphrase("correct horse")
    assert a == b and a.secret != b"correct horse".ljust(32, b"\0")
    assert LinkKey.from_passphrase("correct horse", salt="fleet-7") != a  # the salt matters
    assert LinkKey.parse(a.hex(), "k") == a  # a derived key round-trips through its key file
    assert LinkKey.generate() != LinkKey.generate() and len(LinkKey.generate().secret) == 32
    with pytest.raises(ConfigError, match="not a regular file"):
        LinkKey.from_file("/dev/zero")  # refused at once, not read forever


def test_authenticated_frames_through_the_camera():
    tx = FrameRenderer(key=KEY, counter=4094)
    cam = CameraModel(np.random.default_rng(1), layout=tx.layout)
    rx, eve = Receiver(key=KEY), Receiver(key=OTHER)
    pose = RelativePose.from_screen_distance(1.0, math.radians(15))
    shots = [cam.capture(tx.render(Packet(0.05 * k, 0.0)), pose, CLEAN).image for k in range(4)]
    for k, img in enumerate(shots):
        r = rx.receive(img)
        assert r.status == "ok" and r.packet is not None
        assert r.packet.seq == (4094 + k) % 4096 and abs(r.packet.v - 0.05 * k) <= 0.6 / 1023 + 1e-9
        assert eve.receive(img).status == "bad_packet"  # another key: never accepted
    assert rx.verifier is not None and rx.verifier.last == 4097
    # the same frames again (a replay, or a second capture of a frame still on screen)
    assert all(rx.receive(img).status == "bad_packet" for img in shots)
    # a receiver without a key does not accept authenticated frames either
    assert Receiver().receive(shots[0]).status == "bad_packet"


def test_cli_frame_and_decode_with_a_key_file(tmp_path, monkeypatch):
    import io
    import json

    import cv2

    from oisac.cli.main import decode, main

    key_file = tmp_path / "key"
    key_file.write_text(bytes(range(40, 72)).hex())
    png = tmp_path / "f.png"
    assert (
        main(
            [
                "frame",
                "--v",
                "0.3",
                "--omega",
                "0",
                "--seq",
                "3000",
                "--key-file",
                str(key_file),
                "-o",
                str(png),
            ]
        )
        == 0
    )
    screen = cv2.imread(str(png), cv2.IMREAD_GRAYSCALE)
    shot = CameraModel(np.random.default_rng(2)).capture(
        screen, RelativePose.from_screen_distance(1.0), CLEAN
    )
    cam_png = tmp_path / "cam.png"
    cv2.imwrite(str(cam_png), shot.image)
    out = io.StringIO()
    decode([cam_png], "default", None, out, key=LinkKey.from_file(key_file))
    rec = json.loads(out.getvalue())
    assert rec["status"] == "ok" and rec["packet"]["seq"] == 3000, rec["reason"]
    monkeypatch.delenv("OISAC_KEY", raising=False)
    out = io.StringIO()
    decode([cam_png], "default", None, out)  # no key: the authenticated frame is not accepted
    assert json.loads(out.getvalue())["status"] == "bad_packet"


def test_a_look_alike_screen_never_takes_over_with_a_key():
    leader_tx = FrameRenderer(key=KEY, counter=10)
    impostor_tx = FrameRenderer()  # a real oisac screen without the key, closer and larger
    cam = CameraModel(np.random.default_rng(7), layout=leader_tx.layout)
    impostor = cam.capture(
        impostor_tx.render(Packet(0.5, 0.1, 3)), RelativePose(0.8 + 0.258, 0.25, 0.0), CLEAN
    )
    leader = cam.capture(
        leader_tx.render(Packet(0.2, 0.0)),
        RelativePose(1.4 + 0.258, -0.3, 0.0),
        CLEAN,
        background=impostor.image,
    )
    keyless = Receiver().receive(leader.image)
    assert (
        keyless.points is not None and np.abs(keyless.points - impostor.points).max() < 1.0
    )  # the largest wins
    keyed = Receiver(key=KEY).receive(leader.image)
    assert (
        keyed.status == "ok" and keyed.packet is not None and abs(keyed.packet.v - 0.2) <= 0.6 / 1023 + 1e-9
    )
    assert np.abs(keyed.points - leader.points).max() < 0.5


def test_a_keyed_receiver_puts_at_most_four_screens_per_image_to_the_mac(monkeypatch):
    cam = CameraModel(np.random.default_rng(8), layout=FrameRenderer().layout)
    impostor_tx = FrameRenderer()
    img = None
    for k, y in enumerate((-1.0, -0.5, 0.0, 0.5, 1.0)):  # five unkeyed screens side by side
        img = cam.capture(
            impostor_tx.render(Packet(0.1 * k, 0.0, k)), RelativePose(2.2, y, 0.0), CLEAN, background=img
        ).image
    assert img is not None
    keyless = Receiver()
    decoded: list[np.ndarray] = []
    original = Receiver._decode

    def counting(self, gray, points, *args):  # type: ignore[no-untyped-def]
        decoded.append(points)
        return original(self, gray, points, *args)

    monkeypatch.setattr(Receiver, "_decode", counting)
    # a quadruple across two neighbouring screens may be tried first; a real screen decodes
    assert keyless.receive(img).status == "ok" and 1 <= len(decoded) <= MAX_KEYED_SCREENS
    decoded.clear()
    r = Receiver(key=KEY).receive(img)
    assert r.status == "bad_packet" and r.packet is None
    assert len(decoded) == 4  # four distinct screens tried, then it stops
    centres = [d.mean(axis=0) for d in decoded]
    assert min(np.hypot(*(a - b)) for i, a in enumerate(centres) for b in centres[i + 1 :]) > 50


def test_authenticated_follower_takes_pose_only_from_accepted_packets():
    from oisac.control.follower import Follower, FollowerConfig
    from oisac.link.receiver import RxResult
    from oisac.sensing.camera import CameraIntrinsics
    from oisac.sensing.geometry import Mount, screen_points_camera

    intr, lay = CameraIntrinsics.default(), FrameRenderer().layout
    pts = intr.project(screen_points_camera(RelativePose(0.9, 0.0, 0.0), lay, Mount(), lay.marker_centres_px))
    f = Follower(FollowerConfig(authenticated=True), intr, lay)
    f.observe(0.0, RxResult("bad_packet", pts, None, "authentication failed"))
    f.step(0.0, np.array([0.75, 0.0, 0.0]))
    assert f.s_meas is None
    f.observe(0.1, RxResult("ok", pts, Packet(0.1, 0.0, 1)))
    f.step(0.1, np.array([0.75, 0.0, 0.0]))
    assert f.s_meas is not None and abs(f.s_meas[0] - 0.9) < 1e-6


def test_forgery_campaign_through_the_full_decoder():
    from oisac.experiments.security import FORGERY_BOUND, FORGERY_BOUND_PER_IMAGE, forgery_campaign

    r = forgery_campaign(3000, seed=9)
    assert r["accepted"] == 0 and r["frames"] == 3000
    assert pytest.approx(4 * 6 / 2**24) == FORGERY_BOUND  # at most 4 copy decodings per image
    assert pytest.approx(4 * 6 / 2**24) == FORGERY_BOUND_PER_IMAGE


class _Clock:
    """A settable clock, seconds."""

    def __init__(self, t: float) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def _leader_bits(leader: FrameRenderer, v: float) -> np.ndarray:
    """The coded bits of the leader's next frame (the renderer picks its counter)."""
    leader.data_matrix(Packet(v, 0.0))
    return encode_default(Packet(v, 0.0), LIM, KEY, leader.counter - 1)


def test_clock_counters_survive_restarts_of_either_robot():
    t0 = 1_765_000_000.0  # a Unix time: counters far beyond 4096
    leader_clock, follower_clock = _Clock(t0), _Clock(t0 + 0.05)
    leader = FrameRenderer(key=KEY, clock=leader_clock)
    first = _leader_bits(leader, 0.3)
    assert leader.counter - 1 == int(t0 * 1000)  # milliseconds of the leader's clock
    # a plain-counter receiver starting now cannot place the high bits; a clock one can
    with pytest.raises(DecodeError):
        decode_default(first, None, LIM, FreshnessVerifier(KEY))
    follower = FreshnessVerifier(KEY, clock=follower_clock)
    assert decode_default(first, None, LIM, follower).v == pytest.approx(0.3, abs=1e-3)
    assert follower.last == int(t0 * 1000)
    for k in range(40):
        leader_clock.t += 1 / 16
        follower_clock.t += 1 / 16
        if k == 20:  # the follower restarts: a new verifier, no saved state
            follower = FreshnessVerifier(KEY, clock=follower_clock)
        got = decode_default(_leader_bits(leader, 0.01 * k), None, LIM, follower)
        assert got.v == pytest.approx(0.01 * k, abs=1e-3)
    # the leader restarts with a fresh counter; its clock makes the next counters newer
    leader = FrameRenderer(key=KEY, clock=leader_clock)
    leader_clock.t += 2.0
    follower_clock.t += 2.0
    assert decode_default(_leader_bits(leader, -0.2), None, LIM, follower).v == pytest.approx(-0.2, abs=1e-3)
    # within one millisecond the counter still advances by one per frame
    a, b = _leader_bits(leader, 0.0), _leader_bits(leader, 0.0)
    assert decode_default(a, None, LIM, follower).seq != decode_default(b, None, LIM, follower).seq


@pytest.mark.parametrize(
    ("age", "accepted"),
    [(-0.4, True), (0.0, True), (2.5, True), (7.5, True), (-0.7, False), (8.0, False), (60.0, False)],
)
def test_clock_counters_accept_only_a_bounded_age(age, accepted):
    """``age``: how old the frame's counter is on the receiver's clock (negative: leader ahead)."""
    now = 1_765_000_123.456
    counter = int((now - age) * 1000)
    bits = encode_default(Packet(0.2, 0.0), LIM, KEY, counter)
    ver = FreshnessVerifier(KEY, clock=_Clock(now), max_lead=0.5)
    if accepted:
        decode_default(bits, None, LIM, ver)
        assert ver.last == counter
    else:
        with pytest.raises(DecodeError):
            decode_default(bits, None, LIM, ver)
        assert ver.last is None


def test_clock_counters_refuse_replays_and_bad_settings():
    now = _Clock(1_765_000_000.0)
    ver = FreshnessVerifier(KEY, clock=now)
    recorded = [encode_default(Packet(0.1, 0.0), LIM, KEY, int(now.t * 1000) + 60 * k) for k in range(5)]
    for bits in recorded:
        decode_default(bits, None, LIM, ver)
    now.t += 1.0  # played back a second later, still inside the clock window: not newer
    for bits in recorded:
        with pytest.raises(DecodeError, match="replayed"):
            decode_default(bits, None, LIM, ver)
    for bad in (-0.1, 5.0, math.nan, "1"):
        with pytest.raises(InputError, match="max_lead"):
            FreshnessVerifier(KEY, clock=now, max_lead=bad)  # type: ignore[arg-type]
    for bad_counter in (-1, 1.5, True):
        with pytest.raises(InputError, match="counter"):
            FrameRenderer(key=KEY, counter=bad_counter)  # type: ignore[arg-type]


def test_clock_counter_frames_through_the_camera_to_a_restarted_receiver():
    clock = _Clock(1_765_000_000.0)
    tx = FrameRenderer(key=KEY, clock=clock)
    cam = CameraModel(np.random.default_rng(2), layout=tx.layout)
    pose = RelativePose.from_screen_distance(1.2, math.radians(10))
    for k in range(3):
        clock.t += 1 / 16
        img = cam.capture(tx.render(Packet(0.1 * k, 0.05)), pose, CLEAN).image
        clock.t += 0.1  # the frame reaches the follower's camera a little later
        r = Receiver(key=KEY, clock=clock).receive(img)  # a fresh receiver every frame
        assert r.status == "ok" and r.packet is not None
        assert abs(r.packet.v - 0.1 * k) <= 0.6 / 1023 + 1e-9
        assert r.packet.seq == tx.counter - 1 - (tx.counter - 1) // 4096 * 4096


def test_receiver_allows_a_configured_clock_lead():
    leader_clock, follower_clock = _Clock(1_765_000_000.0), _Clock(1_765_000_000.0)
    leader_clock.t += 1.0  # the leader's clock runs a second ahead
    tx = FrameRenderer(key=KEY, clock=leader_clock)
    cam = CameraModel(np.random.default_rng(3), layout=tx.layout)
    img = cam.capture(tx.render(Packet(0.2, 0.0)), RelativePose.from_screen_distance(1.0, 0.0), CLEAN).image
    assert Receiver(key=KEY, clock=follower_clock).receive(img).status == "bad_packet"
    r = Receiver(key=KEY, clock=follower_clock, max_lead=1.5).receive(img)
    assert r.status == "ok" and r.packet is not None and abs(r.packet.v - 0.2) <= 0.6 / 1023 + 1e-9


def test_keygen_writes_a_private_key_file_and_derives_passphrase_keys(tmp_path, capsys):
    import io
    import stat

    from oisac.cli.main import keygen, main

    path = tmp_path / "link.key"
    assert main(["keygen", "-o", str(path)]) == 0
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    key = LinkKey.from_file(path)
    assert len(key.secret) == 32
    assert main(["keygen", "-o", str(path)]) == 2  # never overwrites a key
    assert "cannot create key file" in capsys.readouterr().err
    derived = tmp_path / "fleet.key"
    assert keygen(derived, True, "fleet-7", stdin=io.StringIO("correct horse\n")) == 0
    assert LinkKey.from_file(derived) == LinkKey.from_passphrase("correct horse", "fleet-7")
