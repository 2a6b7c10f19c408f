"""The blend re-read's arithmetic: cells between their neighbourhood's extremes, split per class."""

import numpy as np
import pytest

import oisac.link.copies as copies_module
from oisac.link.codec import encode_default
from oisac.link.copies import CopyDecoder
from oisac.link.layout import ScreenLayout
from oisac.link.modulation import CellModem, span_level, unmix
from oisac.link.packet import Packet, VelocityLimits
from oisac.link.params import DetectorParams

LAY = ScreenLayout()
ROWS, COLS = LAY.rows_total, LAY.cells_x
BANDS = np.repeat(np.arange(ROWS) // 2, COLS)
MODEM = CellModem(LAY.cells_x, LAY.cells_y)
LIM = VelocityLimits()


def _cells(packet: Packet) -> np.ndarray:
    """(rows_total * cells_x,) cells of ``packet`` in every copy, True for white."""
    bits = encode_default(packet, LIM)
    return np.tile(MODEM.pattern(bits).ravel() > 0, LAY.copies)


def _two_means(v: np.ndarray) -> tuple[float, float]:
    """Threshold and spread of a two-class split (four threshold updates, as unmix's)."""
    thr = 0.5 * (v.min() + v.max())
    spread = 0.0
    for step in range(5):
        lo, hi = v[v <= thr], v[v > thr]
        if lo.size == 0 or hi.size == 0:
            return thr, 0.0
        spread = hi.mean() - lo.mean()
        if step < 4:
            thr = 0.5 * (lo.mean() + hi.mean())
    return thr, spread


def _unmix_reference(s: np.ndarray, older: np.ndarray) -> np.ndarray:
    """unmix written out class by class: each band's cells of each older colour split alone."""
    lo, hi = np.percentile(s, [5, 95])
    span = hi - lo
    out = np.zeros(s.size)
    band_of = BANDS
    for b in range(ROWS // 2):
        for a in (False, True):
            idx = np.flatnonzero((band_of == b) & (older == a))
            v = s[idx]
            thr, spread = _two_means(v)
            if spread < 0.2 * span:
                same = (hi - v.mean() if a else v.mean() - lo) < 0.2 * span
                out[idx] = 1.0 if same == a else -1.0
            else:
                out[idx] = (v - thr) / spread
    return out


def test_span_level_of_a_matrix_under_one_offset_and_gain_is_its_cells():
    cells = _cells(Packet(0.2, -0.1, 7))
    got = span_level(35.0 + 140.0 * cells, ROWS, COLS, 5)
    assert np.abs(got - cells).max() < 1e-12


@pytest.mark.parametrize("seq", range(8, 12))
def test_span_level_takes_a_flare_across_the_matrix_off_the_cells(seq):
    cells = _cells(Packet(-0.3, 0.15, seq))
    flare = np.tile(np.linspace(90.0, 0.0, COLS), ROWS)
    raw = 40.0 + 60.0 * cells + flare
    assert raw[~cells].max() > raw[cells].min()  # one threshold cannot split them
    got = span_level(raw, ROWS, COLS, 5)
    assert got[~cells].max() < 0.4 and got[cells].min() > 0.6


@pytest.mark.parametrize("seed", range(6))
def test_unmix_is_each_band_and_colour_split_alone(seed):
    rng = np.random.default_rng(seed)
    older = _cells(Packet(float(rng.uniform(-0.5, 0.5)), 0.0, int(rng.integers(4096))))
    newer = _cells(Packet(float(rng.uniform(-0.5, 0.5)), 0.1, int(rng.integers(4096))))
    w = np.repeat(np.linspace(rng.uniform(0.2, 0.8), rng.uniform(0.2, 0.8), ROWS), COLS)
    s = 30.0 + 150.0 * (w * older + (1 - w) * newer) + rng.normal(0.0, 4.0, older.size)
    got = unmix(s, older, BANDS)
    assert np.abs(got - _unmix_reference(s, older)).max() < 1e-9
    assert np.array_equal(got > 0, newer)


def test_a_matrix_of_one_packet_is_not_reread_for_a_second(monkeypatch):
    calls = []
    real = copies_module.unmix
    monkeypatch.setattr(copies_module, "unmix", lambda *a: calls.append(1) or real(*a))
    packet = Packet(0.25, 0.05, 11)
    means = 40.0 + 150.0 * _cells(packet) + np.random.default_rng(0).normal(0.0, 4.0, ROWS * COLS)
    decoder = CopyDecoder(LAY, LIM, None)
    budget = [4]
    got, _, _ = decoder.decode(means, {}, budget)
    assert got is not None and got.seq == 11
    assert calls == [] and budget == [3]  # one decoding, no re-read


def test_bad_blend_window_is_refused_naming_it():
    with pytest.raises(ValueError, match="blend_window"):
        DetectorParams(blend_window=4)


def _blend_means(older: Packet, newer: Packet, w_old: float) -> np.ndarray:
    rng = np.random.default_rng(1)
    mixed = w_old * _cells(older) + (1.0 - w_old) * _cells(newer)
    return 40.0 + 150.0 * mixed + rng.normal(0.0, 3.0, ROWS * COLS)


@pytest.mark.parametrize(("second_read", "want"), [(True, 21), (False, 20)])
def test_the_second_read_of_a_decoded_blend_can_be_turned_off(second_read, want):
    means = _blend_means(Packet(0.3, 0.1, 20), Packet(-0.2, -0.05, 21), 0.72)
    decoder = CopyDecoder(LAY, LIM, None, DetectorParams(blend_second_read=second_read))
    got, _, _ = decoder.decode(means, {}, [4])
    assert got is not None and got.seq == want


def test_a_bad_second_read_setting_is_refused_naming_it():
    with pytest.raises(ValueError, match="blend_second_read"):
        DetectorParams(blend_second_read=1)  # type: ignore[arg-type]
