"""Independent, hard cases for camera frames exposed while the leader's screen changes packet.

Written from the receiver's stated contract and the public API only, without reading the
decoder (how copies, cells or codewords are read). A *blend* is built on the screen images: row
``i`` of the screen shows ``w_i * P1 + (1 - w_i) * P2`` with ``w`` constant or drifting linearly
from the top row to the bottom one (a rolling shutter), rounded to uint8. A *torn* frame shows
P1's screen above the row between the data matrix's two copies of the packet and P2's below
(or the other way round). A *flare* scales the screen's contrast to 0.6 and adds a brightness
ramp of up to 100 grey levels falling to 0 across the data matrix (left to right, right to left
or top to bottom). The screens are filmed by :class:`~oisac.sim.camera_model.CameraModel` and
read in order by one stateful :class:`~oisac.link.receiver.Receiver` a case.

The contract checked:

1. A blend is never accepted as a wrong packet: whatever is accepted is one of the packets on
   the screen (v, omega within half a quantisation step, the same seq). Asserted on every image
   of every case, including the stress sweep of any weights, blur, noise, flare and history.
2. After P1 was decoded (in one of the last two images), a blend with weights in [0.35, 0.65]
   gives P2 (0.5-1.2 m, yaw within 20 degrees, defocus <= 1 px, noise <= 3, with or without
   flare).
3. A cold receiver given a blend of 0.7-0.8 of P1 gives P2 (the newer), and then an even blend
   (0.45-0.55) of P2 and P3 gives P3.
4. A blend mostly of the newer packet gives P2, never P1.
5. A frame torn exactly between its copies gives the newer packet, whichever copy shows it.
6. With a key, claims 1-4 hold with the renderer's counters as seq, and once P2 was taken from a
   blend, P1's screen shown again is refused (a replay).

Where the receiver falls short of claims 2 and 3 today, the cases are kept as strict xfails
(``raises=AssertionError``: a wrong packet or a failed precondition still fails them): a cold
receiver reads a blend of 0.8 of P1 as P1 (claim 3 holds to about 0.77, less at 1.2 m with
defocus 1 px and noise 3), and one packet pair of ``HARD_PAIRS`` is not separated from an even
blend without a key, whatever the camera. (The other three pairs failed so when this file was
written; the receiver was then changed, and they pass.)

Every random source is a seeded ``numpy.random.Generator``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from itertools import product

import numpy as np
import pytest

from oisac.link.auth import LinkKey
from oisac.link.packet import Packet
from oisac.link.receiver import Receiver
from oisac.link.results import RxResult
from oisac.link.transmitter import FrameRenderer
from oisac.sensing.geometry import RelativePose
from oisac.sim.camera_model import CameraEffects, CameraModel

LAYOUT = FrameRenderer().layout
H, W = LAYOUT.height_px, LAYOUT.width_px
X0, Y0, X1, Y1 = LAYOUT.data_rect_px
SEAM = round((Y0 + Y1) / 2)  # the screen row between the two copies of the packet
SEQ_MOD = 4096
V_TOL = 0.6 / 1023 + 1e-9
OMEGA_TOL = 0.2 / 1023 + 1e-9
#: An image in which the screen is lost (the camera sees mid-grey only).
LOST = np.full((480, 640, 3), 128, dtype=np.uint8)

Shoot = Callable[[np.ndarray], np.ndarray]

# ------------------------------------------------------------------------------------ helpers


def draw_packets(rng: np.random.Generator, counters: list[int]) -> list[Packet]:
    """Packets with random velocities (far apart), seq the counters' low 12 bits."""
    out: list[Packet] = []
    while len(out) < len(counters):
        v, omega = float(rng.uniform(-0.6, 0.6)), float(rng.uniform(-0.2, 0.2))
        if all(abs(v - p.v) > 0.05 and abs(omega - p.omega) > 0.02 for p in out):
            out.append(Packet(v, omega, counters[len(out)] % SEQ_MOD))
    return out


def link(
    seed: int, n: int, seq0: int, keyed: bool = False, counters: list[int] | None = None
) -> tuple[list[np.ndarray], list[Packet], Receiver]:
    """Screens of ``n`` packets, the packets as a receiver must read them, and a receiver.

    Packet ``i`` is the leader's frame number ``seq0 + i`` (or ``counters[i]``): its seq is that
    number mod 4096, and with a key the renderer stamps that number as its counter.
    """
    rng = np.random.default_rng(seed)
    counters = list(range(seq0, seq0 + n)) if counters is None else counters
    packets = draw_packets(rng, counters)
    key = LinkKey(rng.bytes(32)) if keyed else None
    screens, rx = transmit(packets, counters, key)
    return screens, packets, rx


def transmit(
    packets: list[Packet], counters: list[int], key: LinkKey | None
) -> tuple[list[np.ndarray], Receiver]:
    """The leader's screens of ``packets`` (frame numbers ``counters``) and a fresh receiver."""
    if key is None:
        tx = FrameRenderer()
        return [tx.render(p) for p in packets], Receiver()
    screens = [FrameRenderer(key=key, counter=c).render(p) for c, p in zip(counters, packets, strict=True)]
    return screens, Receiver(key=key)


def camera(
    seed: int, distance: float, yaw_deg: float, defocus: float, noise: float, lateral: float = 0.0
) -> Shoot:
    """A follower camera at a fixed pose (``lateral`` m to the left): screen in, image out."""
    cam = CameraModel(np.random.default_rng(seed), layout=LAYOUT)
    on_axis = RelativePose.from_screen_distance(distance, math.radians(yaw_deg))
    pose = RelativePose(on_axis.x, on_axis.y + lateral, on_axis.gamma)
    effects = CameraEffects(defocus_sigma_px=defocus, noise_sigma=noise)
    return lambda screen: cam.capture(screen, pose, effects).image


def mix(first: np.ndarray, second: np.ndarray, w_top: float, w_bottom: float) -> np.ndarray:
    """Rows of ``w * first + (1 - w) * second``, ``w`` linear from the top row to the bottom."""
    w = np.linspace(w_top, w_bottom, H)[:, None]
    return w * first + (1.0 - w) * second


def step_mix(first: np.ndarray, second: np.ndarray, row: float, width: float) -> np.ndarray:
    """A steep rolling-shutter change: ``first`` above ``row``, ``second`` below, over ``width`` rows."""
    t = (np.arange(H) - row) / max(width, 1e-6)
    w = (1.0 - np.clip(t + 0.5, 0.0, 1.0))[:, None]
    return w * first + (1.0 - w) * second


def flare(light: np.ndarray, direction: str | None, peak: float = 100.0) -> np.ndarray:
    """Contrast scaled to 0.6 and a ramp from ``peak`` to 0 added across the data matrix."""
    if direction is None:
        return light
    if direction == "tb":
        ramp = 1.0 - np.clip((np.arange(H) - Y0) / (Y1 - Y0), 0.0, 1.0)[:, None]
    else:
        t = np.clip((np.arange(W) - X0) / (X1 - X0), 0.0, 1.0)[None, :]
        ramp = 1.0 - t if direction == "lr" else t
    return 0.6 * light + peak * ramp


def screen(light: np.ndarray, direction: str | None = None, peak: float = 100.0) -> np.ndarray:
    """What the panel shows: ``light`` (float or uint8) under a flare, rounded to uint8."""
    out = flare(np.asarray(light, dtype=np.float64), direction, peak)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def torn(top: np.ndarray, bottom: np.ndarray, row: int = SEAM) -> np.ndarray:
    """``top``'s screen above ``row``, ``bottom``'s from it down."""
    out = bottom.copy()
    out[:row] = top[:row]
    return out


def same(got: Packet, want: Packet) -> bool:
    """The decoded packet is ``want`` (within quantisation)."""
    return (
        got.seq == want.seq
        and abs(got.v - want.v) <= V_TOL
        and abs(got.omega - want.omega) <= OMEGA_TOL
        and got.accel == want.accel
        and got.relay is None
        and got.plan is None
    )


def read(result: RxResult, shown: dict[str, Packet], what: str) -> str | None:
    """Name of the accepted packet among those ``shown``, None if none; fails on a wrong one.

    Claim 1: every decoded screen (the primary result and every sighting) is a shown packet.
    """
    decoded = [s.packet for s in result.sightings]
    if result.packet is not None:
        decoded.insert(0, result.packet)
    for packet in decoded:
        if not any(same(packet, p) for p in shown.values()):
            pytest.fail(f"WRONG PACKET accepted from {what}: {packet}; the screen showed {shown}")
    if result.packet is None:
        return None
    return next(name for name, p in shown.items() if same(result.packet, p))


def see(rx: Receiver, image: np.ndarray, shown: dict[str, Packet], what: str) -> tuple[str | None, str]:
    """Receive ``image``; the name of the packet accepted (claim 1 checked) and the reason."""
    result = rx.receive(image)
    return read(result, shown, what), result.reason


def require(rx: Receiver, image: np.ndarray, name: str, packet: Packet) -> None:
    """A case's precondition: ``image`` (of ``packet`` alone) gives ``packet``.

    Fails with ``pytest.fail``, not an AssertionError, so an xfail case cannot hide it.
    """
    got, reason = see(rx, image, {name: packet}, f"{name} alone")
    if got != name:
        pytest.fail(f"precondition: {name} alone was not decoded ({reason!r})")


def profile(name: str, lo: float, hi: float) -> tuple[float, float]:
    """``(w_top, w_bottom)`` of a weight profile: constant at the middle, drifting up or down."""
    return {"const": ((lo + hi) / 2, (lo + hi) / 2), "up": (lo, hi), "down": (hi, lo)}[name]


# ------------------------------------------------------- claim 2: even blends after decoding P1

DISTANCES = (0.5, 0.62, 0.75, 0.9, 1.05, 1.2)
YAWS = (-20.0, -11.0, 0.0, 6.0, 14.0, 20.0)
#: (w_top, w_bottom) of P1 over the screen, all within [0.35, 0.65].
EVEN = ((0.5, 0.5), (0.35, 0.35), (0.65, 0.65), (0.35, 0.65), (0.65, 0.35), (0.42, 0.58))
FLARES = (None, "lr", "rl", "tb")


def _even_cases() -> list[object]:
    rng = np.random.default_rng(20240611)
    cases = []
    for (a, distance), (b, weights) in product(enumerate(DISTANCES), enumerate(EVEN)):
        yaw = YAWS[(a + b) % len(YAWS)]
        glare = FLARES[(a + 2 * b) % len(FLARES)]
        keyed = (a + 2 * b) % 3 == 0
        history = ("last", "gap")[(a // 2 + b) % 2]
        seq0 = (4095, 4094, int(rng.integers(0, 4094)))[(a + b) % 3]
        defocus, noise = float(rng.uniform(0.0, 1.0)), float(rng.uniform(0.0, 3.0))
        case = (distance, yaw, weights, glare, defocus, noise, history, keyed, seq0, 100 + 6 * a + b)
        label = f"{distance}m-{yaw:+.0f}deg-w{weights[0]}-{weights[1]}-{glare}-{history}"
        cases.append(pytest.param(*case, id=f"{label}-{'key' if keyed else 'nokey'}-s{seq0}"))
    return cases


def _flare_cases() -> list[object]:
    rng = np.random.default_rng(77)
    cases = []
    for (g, glare), (b, weights) in product(enumerate(("lr", "rl", "tb")), enumerate(EVEN[:5])):
        i = 5 * g + b
        distance = (0.5, 0.7, 0.85, 1.0, 1.2)[(g + b) % 5]
        yaw = (-20.0, -8.0, 0.0, 9.0, 20.0)[(2 * g + b + 1) % 5]
        seq0, keyed = int(rng.integers(0, 4094)), (g + b // 2) % 2 == 1
        defocus, noise = float(rng.uniform(0.3, 1.0)), float(rng.uniform(1.0, 3.0))
        case = (distance, yaw, weights, glare, defocus, noise, "last", keyed, seq0, 300 + i)
        label = f"flare-{glare}-{distance}m-{yaw:+.0f}deg-w{weights[0]}-{weights[1]}"
        cases.append(pytest.param(*case, id=f"{label}-{'key' if keyed else 'nokey'}"))
    return cases


@pytest.mark.parametrize(
    ("distance", "yaw", "weights", "glare", "defocus", "noise", "history", "keyed", "seq0", "seed"),
    _even_cases() + _flare_cases(),
)
def test_even_blend_after_p1_gives_p2(
    distance: float,
    yaw: float,
    weights: tuple[float, float],
    glare: str | None,
    defocus: float,
    noise: float,
    history: str,
    keyed: bool,
    seq0: int,
    seed: int,
) -> None:
    (s1, s2), (p1, p2), rx = link(seed, 2, seq0, keyed)
    shoot = camera(seed, distance, yaw, defocus, noise)
    require(rx, shoot(screen(s1, glare)), "P1", p1)
    if history == "gap":  # the screen lost for one image: P1 was decoded two images ago
        assert see(rx, LOST, {}, "the lost image")[0] is None
    blend = screen(mix(s1, s2, *weights), glare)
    got, reason = see(rx, shoot(blend), {"P1": p1, "P2": p2}, f"blend w={weights}")
    assert got == "P2", reason


@pytest.mark.parametrize("step", range(10))
@pytest.mark.parametrize("keyed", [False, True])
def test_even_blend_sub_pixel_placement(step: int, keyed: bool) -> None:
    """Half-millimetre steps of distance and sideways: the cells move by about 0.26 px a step."""
    distance = 0.95 + 0.0005 * step
    (s1, s2), (p1, p2), rx = link(500 + step, 2, 4000 + step, keyed)
    shoot = camera(step, distance, 7.0, 0.8, 2.5, lateral=0.0005 * step)
    require(rx, shoot(s1), "P1", p1)
    weights = profile(("const", "up", "down")[step % 3], 0.36, 0.64)
    got, reason = see(rx, shoot(screen(mix(s1, s2, *weights))), {"P1": p1, "P2": p2}, "blend")
    assert got == "P2", reason


@pytest.mark.parametrize("seq0", [4094, 4095, 0, 2047])
@pytest.mark.parametrize("keyed", [False, True])
def test_chain_of_even_blends(seq0: int, keyed: bool) -> None:
    """A video where every frame after the first is an even blend: each gives the newer packet."""
    screens, packets, rx = link(600 + seq0, 5, seq0, keyed)
    shoot = camera(seq0, 0.8, -12.0, 0.6, 2.0)
    require(rx, shoot(screens[0]), "P0", packets[0])
    rng = np.random.default_rng(seq0)
    for i in range(1, 5):
        weights = (float(rng.uniform(0.35, 0.65)), float(rng.uniform(0.35, 0.65)))
        shown = {f"P{i - 1}": packets[i - 1], f"P{i}": packets[i]}
        got, reason = see(rx, shoot(screen(mix(screens[i - 1], screens[i], *weights))), shown, f"blend {i}")
        assert got == f"P{i}", (weights, reason)


#: Consecutive packet pairs whose even blends an unkeyed receiver did not separate when this file
#: was written. Found by a search over 300 random pairs (``default_rng(50000 + i)``) and one
#: sweep case; the literal values encode exactly as the drawn ones did. The first three failed
#: where a cell's block of neighbours, mirrored at the matrix's edge, held no cell black in both
#: frames; with blocks moved inwards instead they pass. s1709 still fails: 5 x 5 blocks in its
#: middle columns hold no cell black in both packets.
HARD_PAIRS = {
    "wrap4095": (Packet(-0.3584, 0.1862, 4095), Packet(0.5656, -0.1286, 0)),
    "s3200": (Packet(0.4102, 0.147, 3200), Packet(0.2345, -0.186, 3201)),
    "s595": (Packet(0.1149, -0.1618, 595), Packet(-0.3163, 0.0162, 596)),
    "s1709": (Packet(0.3373, 0.0491, 1709), Packet(-0.2869, 0.0884, 1710)),
}


def _hard_limit(what: str) -> pytest.MarkDecorator:
    return pytest.mark.xfail(
        strict=True,
        raises=AssertionError,
        reason=(
            f"claim 2 fails for some packet pairs without a key: here {what}, at every pose and "
            "camera seed tried (12 of 12: 0.5-1.2 m, -20..20 deg, defocus 0.5, noise 1.5), so it is "
            "the packets' content, not the camera (blocks of 5 x 5 cells with no cell black in both "
            "packets); the same velocities with a key pass"
        ),
    )


NO_PACKET = _hard_limit("the even blend gives no packet ('crc mismatch')")
OLD_PACKET = _hard_limit("the blend of 0.65 of P1 gives P1 back, not P2")


def _hard_cases() -> list[object]:
    plan = (
        ("wrap4095", 0.35, []),
        ("wrap4095", 0.5, []),
        ("wrap4095", 0.65, []),
        ("s3200", 0.35, []),
        ("s3200", 0.5, []),
        ("s595", 0.5, []),
        ("s595", 0.65, []),
        ("s1709", 0.35, []),
        ("s1709", 0.55, [NO_PACKET]),
        ("s1709", 0.65, [OLD_PACKET]),
    )
    cases = []
    for pair, w, marks in plan:
        for distance, yaw in ((0.6, -15.0), (1.1, 18.0)):
            cases.append(
                pytest.param(pair, w, distance, yaw, False, id=f"{pair}-w{w}-{distance}m-nokey", marks=marks)
            )
        cases.append(pytest.param(pair, w, 0.8, 5.0, True, id=f"{pair}-w{w}-0.8m-key"))
    return cases


@pytest.mark.parametrize(("pair", "w", "distance", "yaw", "keyed"), _hard_cases())
def test_even_blend_of_hard_packet_pairs(
    pair: str, w: float, distance: float, yaw: float, keyed: bool
) -> None:
    p1, p2 = HARD_PAIRS[pair]
    key = LinkKey(np.random.default_rng(p1.seq).bytes(32)) if keyed else None
    (s1, s2), rx = transmit([p1, p2], [p1.seq, p1.seq + 1], key)
    shoot = camera(p1.seq + int(distance * 10), distance, yaw, 0.5, 1.5)
    require(rx, shoot(s1), "P1", p1)
    got, reason = see(rx, shoot(screen(mix(s1, s2, w, w))), {"P1": p1, "P2": p2}, f"blend w={w}")
    assert got == "P2", reason


# --------------------------------------- claim 3: mostly-old blend to a cold receiver, then even


#: A blend of 0.8 of P1 all over the screen (the claim's upper bound): a cold receiver reads P1.
HEAVY_OLD_LIMIT = pytest.mark.xfail(
    strict=True,
    raises=AssertionError,
    reason=(
        "claim 3 holds only up to about 0.77 of P1: a cold receiver given a uniform blend of 0.8 "
        "of P1 accepts P1, not P2 (24 of 24 poses and seeds at 0.5-1.2 m, -20..12 deg, even with "
        "no defocus and no noise; 0.76 gives P2 in 24/24, 0.78 in 12/24, 0.795 in 3/24)"
    ),
)


def _cold_cases() -> list[object]:
    rng = np.random.default_rng(31337)
    cases = []
    old_profiles = (("const", 0.7, 0.7), ("const", 0.8, 0.8), ("const", 0.75, 0.75), ("up",), ("down",))
    for (a, distance), (b, old) in product(enumerate((0.5, 0.7, 0.9, 1.2)), enumerate(old_profiles)):
        i = 5 * a + b
        w_old = profile(old[0], 0.7, 0.8) if len(old) == 1 else (old[1], old[2])
        w_even = profile(("const", "up", "down")[(a + b) % 3], 0.45, 0.55)
        yaw = (-20.0, -7.0, 0.0, 12.0, 20.0)[(a + b) % 5]
        keyed = (a // 2 + b) % 2 == 1
        j = (a + 2 * b) % 3
        seq0 = (4094, 4093, int(rng.integers(0, 4093)))[j] if keyed else (4095, 4094, 17)[j]
        defocus, noise = float(rng.uniform(0.0, 1.0)), float(rng.uniform(0.0, 3.0))
        case = (distance, yaw, w_old, w_even, defocus, noise, keyed, seq0, 700 + i)
        label = f"{distance}m-{yaw:+.0f}deg-old{w_old[0]}-{w_old[1]}-even{w_even[0]}-{w_even[1]}"
        marks = [HEAVY_OLD_LIMIT] if min(w_old) >= 0.8 else []
        cases.append(pytest.param(*case, id=f"{label}-{'key' if keyed else 'nokey'}-s{seq0}", marks=marks))
    return cases


#: At the far, blurred and noisy corner of the bounds the limit of claim 3 is lower still.
WORST_OLD_LIMIT = pytest.mark.xfail(
    strict=True,
    raises=AssertionError,
    reason=(
        "claim 3 at 1.2 m with defocus 1 px and noise 3: a cold receiver given a blend of 0.75 of P1 "
        "accepts P1, not P2 (the same for 8 of 8 camera seeds; at 1.2 m with that camera, 0.72 "
        "fails in 2 of 16 poses and seeds, 0.74 in 6, 0.75 in 11; 0.7 passes in 16 of 16)"
    ),
)


def _worst_cold_cases() -> list[object]:
    """1.2 m, defocus 1 px, noise 3: 0.7 of P1 gives P2, 0.75 does not (the seeds are arbitrary)."""
    cases = []
    for yaw, keyed, seq0, seed in (
        (-20.0, False, 4094, 7252),
        (0.0, True, 2046, 7323),
        (20.0, False, 2049, 7344),
        (20.0, True, 4094, 7357),
    ):
        for w, marks in ((0.7, []), (0.75, [WORST_OLD_LIMIT])):
            case = (1.2, yaw, (w, w), (0.45, 0.55), 1.0, 3.0, keyed, seq0, seed)
            label = f"worst-1.2m-{yaw:+.0f}deg-old{w}-{'key' if keyed else 'nokey'}-s{seq0}"
            cases.append(pytest.param(*case, id=label, marks=marks))
    return cases


@pytest.mark.parametrize(
    ("distance", "yaw", "w_old", "w_even", "defocus", "noise", "keyed", "seq0", "seed"),
    _cold_cases() + _worst_cold_cases(),
)
def test_cold_mostly_old_blend_gives_newer_then_next(
    distance: float,
    yaw: float,
    w_old: tuple[float, float],
    w_even: tuple[float, float],
    defocus: float,
    noise: float,
    keyed: bool,
    seq0: int,
    seed: int,
) -> None:
    (s1, s2, s3), (p1, p2, p3), rx = link(seed, 3, seq0, keyed)
    shoot = camera(seed, distance, yaw, defocus, noise)
    got, reason = see(rx, shoot(screen(mix(s1, s2, *w_old))), {"P1": p1, "P2": p2}, "mostly-P1 blend")
    assert got == "P2", reason
    got, reason = see(rx, shoot(screen(mix(s2, s3, *w_even))), {"P2": p2, "P3": p3}, "even P2/P3 blend")
    assert got == "P3", reason


# ---------------------------------------------------------------- claim 4: mostly-new blends


def _new_cases() -> list[object]:
    rng = np.random.default_rng(4444)
    cases = []
    new_weights = ((0.3, 0.3), (0.2, 0.2), (0.1, 0.1), (0.05, 0.3), (0.3, 0.05))
    for (h, history), (b, weights) in product(enumerate(("cold", "after-P1")), enumerate(new_weights)):
        i = 5 * h + b
        for keyed in (False, True):
            distance = (0.5, 0.68, 0.83, 1.0, 1.2)[(b + keyed + 2 * h) % 5]
            yaw = (-20.0, -5.0, 0.0, 10.0, 20.0)[(2 * b + keyed + h) % 5]
            seq0 = (
                (4095, int(rng.integers(0, 4094)))[(b + h) % 2] if not keyed else int(rng.integers(0, 4094))
            )
            defocus, noise = float(rng.uniform(0.0, 1.0)), float(rng.uniform(0.0, 3.0))
            seed = 900 + 2 * i + keyed
            case = (distance, yaw, weights, history, defocus, noise, keyed, seq0, seed)
            label = f"{history}-{distance}m-{yaw:+.0f}deg-w{weights[0]}-{weights[1]}"
            cases.append(pytest.param(*case, id=f"{label}-{'key' if keyed else 'nokey'}-s{seq0}"))
    return cases


@pytest.mark.parametrize(
    ("distance", "yaw", "weights", "history", "defocus", "noise", "keyed", "seq0", "seed"), _new_cases()
)
def test_mostly_new_blend_gives_p2(
    distance: float,
    yaw: float,
    weights: tuple[float, float],
    history: str,
    defocus: float,
    noise: float,
    keyed: bool,
    seq0: int,
    seed: int,
) -> None:
    (s1, s2), (p1, p2), rx = link(seed, 2, seq0, keyed)
    shoot = camera(seed, distance, yaw, defocus, noise)
    if history == "after-P1":
        require(rx, shoot(s1), "P1", p1)
    got, reason = see(rx, shoot(screen(mix(s1, s2, *weights))), {"P1": p1, "P2": p2}, "mostly-P2 blend")
    assert got == "P2", reason


# ------------------------------------------------------- claim 5: torn between the two copies


@pytest.mark.parametrize("seq0", [4095, 1234])
@pytest.mark.parametrize("history", ["cold", "after-P1"])
@pytest.mark.parametrize("new_on_top", [False, True])
@pytest.mark.parametrize(("distance", "yaw"), [(0.5, 20.0), (0.85, -9.0), (1.2, -20.0)])
def test_torn_between_copies_gives_newer(
    distance: float, yaw: float, new_on_top: bool, history: str, seq0: int
) -> None:
    seed = int(distance * 100) + 7 * new_on_top + 3 * (history == "cold") + seq0
    (s1, s2), (p1, p2), rx = link(seed, 2, seq0)
    shoot = camera(seed, distance, yaw, 0.7, 2.0)
    if history == "after-P1":
        require(rx, shoot(s1), "P1", p1)
    frame = torn(s2, s1) if new_on_top else torn(s1, s2)
    got, reason = see(rx, shoot(frame), {"P1": p1, "P2": p2}, "torn frame")
    assert got == "P2", reason


# ------------------------------------------------------------------ claim 6: keyed replays


@pytest.mark.parametrize(
    ("start", "weights", "seq0"),
    [
        ("after-P1", (0.5, 0.5), 100),
        ("after-P1", (0.35, 0.65), 4095),
        ("after-P1", (0.65, 0.35), 2900),
        ("cold", (0.75, 0.75), 3000),
        ("cold", (0.7, 0.8), 4093),
        ("cold", (0.25, 0.25), 11),
    ],
)
def test_keyed_replay_of_p1_after_blend_is_refused(
    start: str, weights: tuple[float, float], seq0: int
) -> None:
    (s1, s2, s3), (p1, p2, p3), rx = link(1200 + seq0, 3, seq0, keyed=True)
    shoot = camera(seq0, 0.75, 10.0, 0.6, 2.0)
    if start == "after-P1":
        require(rx, shoot(s1), "P1", p1)
    got, reason = see(rx, shoot(screen(mix(s1, s2, *weights))), {"P1": p1, "P2": p2}, "blend")
    assert got == "P2", reason
    got, reason = see(rx, shoot(s1), {"P1": p1}, "P1 replayed")
    assert got is None, "a replay of P1 after P2 was accepted"
    assert see(rx, shoot(s3), {"P3": p3}, "P3 alone")[0] == "P3"


# ----------------------------------------------------- claim 1: never a wrong packet (stress)


def _stress_case(i: int) -> object:
    rng = np.random.default_rng(9000 + i)
    kind = ("linear", "linear", "step", "seam")[i % 4]
    history = ("cold", "P1", "other", "P2")[(i // 4) % 4]
    keyed = i % 3 == 0
    case = {
        "kind": kind,
        "history": history,
        "keyed": keyed,
        "w": (float(rng.uniform(0.0, 1.0)), float(rng.uniform(0.0, 1.0))),
        "row": float(rng.uniform(Y0, Y1)),
        "width": float(rng.choice([0.0, 20.0, 120.0])),
        "distance": float(rng.uniform(0.4, 1.6)),
        "yaw": float(rng.uniform(-35.0, 35.0)),
        "defocus": float(rng.choice([0.3, 1.0, 2.0, 3.0])),
        "noise": float(rng.choice([1.0, 3.0, 6.0, 10.0])),
        "glare": (None, "lr", "rl", "tb")[int(rng.integers(0, 4))],
        "peak": float(rng.uniform(40.0, 150.0)),
        "seq0": int(rng.integers(0, 4093)) if keyed else int(rng.choice([4095, rng.integers(0, 4096)])),
        "jump": int(rng.choice([1, 1, 2, 700, 2048])),  # P2's frame number minus P1's
        "seed": 9000 + i,
    }
    return pytest.param(case, id=f"stress{i}-{kind}-{history}-{'key' if keyed else 'nokey'}")


@pytest.mark.parametrize("case", [_stress_case(i) for i in range(96)])
def test_no_wrong_packet_under_any_blend(case: dict[str, object]) -> None:
    """Any weights, steep changes, heavy blur, noise, flare and history: only shown packets."""
    c = case
    keyed, seq0, seed = bool(c["keyed"]), int(c["seq0"]), int(c["seed"])
    jump = int(c["jump"])  # frames from P1 to P2: 1, or the screen skipped some
    counters = [seq0, seq0 + 1, seq0 + 1 + jump, seq0 + 2 + jump]
    screens, packets, rx = link(seed, 4, seq0, keyed, counters)
    p0, p1, p2, p3 = packets
    s0, s1, s2, s3 = screens
    shoot = camera(seed, float(c["distance"]), float(c["yaw"]), float(c["defocus"]), float(c["noise"]))
    glare, peak = c["glare"], float(c["peak"])
    prior = {"cold": None, "P1": ("P1", s1, p1), "other": ("P0", s0, p0), "P2": ("P2", s2, p2)}[c["history"]]
    if prior is not None:
        see(rx, shoot(screen(prior[1], glare, peak)), {prior[0]: prior[2]}, f"{prior[0]} alone, {c}")
    if c["kind"] == "linear":
        light = mix(s1, s2, *c["w"])
    elif c["kind"] == "step":
        light = step_mix(s1, s2, float(c["row"]), float(c["width"]))
    else:  # a blend over the top copy, P2 alone over the bottom one
        light = torn(np.rint(mix(s1, s2, *c["w"])).astype(np.uint8), s2)
    see(rx, shoot(screen(light, glare, peak)), {"P1": p1, "P2": p2}, f"the blend, {c}")
    see(rx, shoot(screen(mix(s2, s3, *c["w"]), glare, peak)), {"P2": p2, "P3": p3}, f"next blend, {c}")
