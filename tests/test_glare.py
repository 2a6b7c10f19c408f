"""A lamp mirrored in a glossy panel: data cells read against their own neighbourhood."""

import math

import numpy as np
import pytest

import oisac.link.copies as copies_module
from oisac.errors import DecodeError, InputError
from oisac.link.codec import decode_default, encode_default
from oisac.link.modulation import CellModem, level
from oisac.link.packet import Packet
from oisac.link.params import DetectorParams
from oisac.link.receiver import Receiver
from oisac.link.transmitter import FrameRenderer
from oisac.sensing.geometry import RelativePose
from oisac.sim.camera_model import CameraEffects, CameraModel

TX = FrameRenderer()
LAY = TX.layout
SENT = Packet(0.27, -0.08, 2345)
TOL_V, TOL_W = 0.6 / 1023 + 1e-9, 0.2 / 1023 + 1e-9


def _same(a: Packet, b: Packet) -> bool:
    return abs(a.v - b.v) <= TOL_V and abs(a.omega - b.omega) <= TOL_W and a.seq == b.seq


def _bump(rows: int, cols: int, centre: tuple[float, float], sigma: float) -> np.ndarray:
    y, x = np.mgrid[0:rows, 0:cols]
    return np.exp(-((x - centre[0]) ** 2 + (y - centre[1]) ** 2) / (2 * sigma**2))


def test_level_places_every_cell_under_a_spot_brighter_than_white_on_its_side():
    rng = np.random.default_rng(5)
    rows, cols = LAY.rows_total, LAY.cells_x
    cells = rng.integers(0, 2, rows * cols).astype(bool)
    # black 30, white 130, plus a spot of 160 grey levels: a black cell there reads 190
    spot = 160 * _bump(rows, cols, (5.0, 7.0), 2.5).ravel()
    samples = 30 + 100 * cells + spot + rng.normal(0, 2, cells.size)
    assert (samples[~cells].max() > samples[cells].min()) and (samples[spot > 100] > 130).any()
    z = level(samples, rows, cols, 5, 0.25)
    assert np.array_equal(z > 0.5, cells)


def test_level_of_an_evenly_lit_matrix_keeps_the_order_of_its_cells():
    rng = np.random.default_rng(6)
    rows, cols = LAY.rows_total, LAY.cells_x
    cells = rng.integers(0, 2, rows * cols).astype(bool)
    samples = 20 + 180 * cells + rng.normal(0, 3, cells.size)
    z = level(samples, rows, cols, 5, 0.25)
    assert np.array_equal(z > 0.5, cells)
    assert np.all(np.abs(z[cells] - 1) < 0.15) and np.all(np.abs(z[~cells]) < 0.15)


def test_a_clean_matrix_never_reads_against_neighbourhoods(monkeypatch):
    def refuse(*args: object, **kwargs: object) -> np.ndarray:
        raise AssertionError("an evenly lit matrix was levelled")

    monkeypatch.setattr(copies_module, "level", refuse)
    cam = CameraModel(np.random.default_rng(12), layout=LAY)
    for distance in (0.6, 1.0, 1.5):
        pose = RelativePose.from_screen_distance(distance, math.radians(-15))
        image = cam.capture(TX.render(SENT), pose, CameraEffects(defocus_sigma_px=0.7, noise_sigma=2.0)).image
        got = Receiver().receive(image)
        assert got.packet is not None and _same(got.packet, SENT)


@pytest.mark.parametrize(
    "field, value",
    [
        ("level_window", 4),
        ("level_window", 1),
        ("level_window", 5.0),
        ("level_floor", 0.0),
        ("level_floor", float("nan")),
        ("blend_max_age", -1),
        ("blend_max_age", True),
    ],
)
def test_bad_level_settings_are_refused_naming_the_field(field, value):
    with pytest.raises(InputError, match=field):
        DetectorParams(**{field: value})


def _cells(packet: Packet) -> np.ndarray:
    """Every copy's cells of ``packet`` (True for white), row-major, as the screen shows them."""
    modem = CellModem(LAY.cells_x, LAY.cells_y)
    bits = encode_default(packet, TX.limits, layout_mask=LAY.check_mask)
    return np.tile(modem.pattern(bits).ravel() > 0, LAY.copies)


def _plain_reads_fail(means: np.ndarray) -> bool:
    modem = CellModem(LAY.cells_x, LAY.cells_y)
    copies = means.reshape(LAY.copies, -1)
    for read in (copies.mean(axis=0), *copies):
        bits, confidence, _ = modem.demodulate(read)
        try:
            decode_default(bits, confidence, TX.limits, None, LAY.check_mask)
        except DecodeError:
            continue
        return False
    return True


@pytest.mark.parametrize("seed", [8, 9])
@pytest.mark.parametrize("direction", ["rightwards", "leftwards"])
def test_cells_on_a_reflections_flank_decode_against_their_neighbourhoods(direction, seed):
    rows, cols = LAY.rows_total, LAY.cells_x
    x = np.mgrid[0:rows, 0:cols][1] / (cols - 1)
    ramp = x if direction == "rightwards" else 1 - x  # (a ramp down the rows leaves each copy
    # within reach of one threshold: the copies alone decode)
    # the flank of a lamp's reflection: the light added rises by 80 grey levels across the
    # matrix, more than the cells' own contrast of 35, so a white cell on the dark side reads
    # darker than a black one on the bright side
    cells = _cells(SENT)
    rng = np.random.default_rng(seed)
    means = np.clip(150 + 80 * ramp.ravel() + 35 * cells + rng.normal(0, 2, cells.size), 0, 255)
    assert _plain_reads_fail(means)
    dec = copies_module.CopyDecoder(LAY, TX.limits, None)
    packet, _, reason = dec.decode(means, {}, [4])
    assert packet is not None and _same(packet, SENT), reason


def test_a_blend_is_reread_only_against_a_packet_shown_just_before(monkeypatch):
    calls: list[int] = []
    real = copies_module.unmix

    def counted(*args: np.ndarray) -> np.ndarray:
        calls.append(1)
        return real(*args)

    monkeypatch.setattr(copies_module, "unmix", counted)
    clean = np.where(_cells(SENT), 200.0, 25.0)
    noise = np.random.default_rng(9).uniform(0, 255, clean.size)  # no packet in it
    for age, reread in [(1, True), (2, True), (3, False), (10, False)]:
        dec = copies_module.CopyDecoder(LAY, TX.limits, None, DetectorParams(blend_max_age=2))
        assert dec.decode(clean, {}, [4])[0] is not None
        for _ in range(age):
            dec.next_image()
        calls.clear()
        assert dec.decode(noise, {}, [4])[0] is None
        assert bool(calls) is reread, age
