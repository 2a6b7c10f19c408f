import numpy as np
import pytest

from oisac.errors import DecodeError, InputError
from oisac.link.codec import (
    DEFAULT_CODED_BITS,
    PAPER_CODED_BITS,
    decode_default,
    decode_paper,
    encode_default,
    encode_paper,
)
from oisac.link.crc import crc24
from oisac.link.modulation import CellModem, FftModem
from oisac.link.packet import Mode, Packet, VelocityLimits, dequantise, quantise

LIM = VelocityLimits()


def test_crc24_check_value():
    # RFC 4880 CRC-24 check value
    assert crc24(b"123456789") == 0x21CF02
    assert crc24(b"") == 0xB704CE


def test_quantisation_error_within_paper_bound_in_default_mode():
    values = np.linspace(-LIM.v_max, LIM.v_max, 10001)
    err = max(abs(dequantise(quantise(v, LIM.v_max, 10), LIM.v_max, 10) - v) for v in values)
    assert err <= LIM.v_max / 512
    # and the paper's own 8-bit quantiser is coarser than its stated bound
    err8 = max(abs(dequantise(quantise(v, LIM.v_max, 8), LIM.v_max, 8) - v) for v in values)
    assert LIM.v_max / 512 < err8 <= LIM.v_max / 255 + 1e-12


def test_default_bits_layout_exact():
    bits = encode_default(Packet(0.0, 0.0, 0), LIM)
    assert bits.shape == (DEFAULT_CODED_BITS,) and bits.dtype == np.uint8
    word = int.from_bytes(np.packbits(bits[:40]).tobytes(), "big")
    # version 1, flags 0, seq 0, v and omega at mid-scale level 512 (round(0.5*1023)=512)
    assert word >> 38 == 1
    assert (word >> 24) & 0xFFF == 0
    assert (word >> 14) & 0x3FF == 512
    assert (word >> 4) & 0x3FF == 512
    assert word & 0xF == 0
    check = int.from_bytes(np.packbits(bits[40:64]).tobytes(), "big")
    assert check == crc24(np.packbits(bits[:40]).tobytes())


@pytest.mark.parametrize("seq", [0, 1, 2047, 4095])
def test_default_round_trip(seq):
    p = Packet(0.4137, -0.1234, seq)
    got = decode_default(encode_default(p, LIM), None, LIM)
    assert got.seq == seq
    assert abs(got.v - p.v) <= LIM.v_max / 1023
    assert abs(got.omega - p.omega) <= LIM.omega_max / 1023


def test_default_corrects_two_byte_errors_and_four_erasures():
    p = Packet(-0.2, 0.15, 1234)
    bits = encode_default(p, LIM)
    two = bits.copy()
    two[[3, 5, 80, 81]] ^= 1  # bytes 0 and 10
    assert decode_default(two, None, LIM).seq == 1234
    four = bits.copy()
    four[[0, 8, 16, 24]] ^= 1  # bytes 0..3
    with pytest.raises(DecodeError):
        decode_default(four, None, LIM)
    conf = np.ones(12)
    conf[:4] = 0.0
    assert decode_default(four, conf, LIM).seq == 1234


def test_default_rejects_random_garbage():
    rng = np.random.default_rng(7)
    accepted = 0
    for _ in range(3000):
        try:
            decode_default(rng.integers(0, 2, 96).astype(np.uint8), rng.random(12), LIM)
            accepted += 1
        except DecodeError:
            pass
    # CRC-24 after RS: expected false accepts ~ 3 * 3000 / 2^24, i.e. none
    assert accepted == 0


def test_paper_bits_exact_repetition():
    p = Packet(LIM.v_max, -LIM.omega_max)  # levels 255 and 0
    bits = encode_paper(p, LIM)
    assert bits.shape == (PAPER_CODED_BITS,)
    assert bits[:32].tolist() == [1] * 32
    assert bits[32:].tolist() == [0] * 32
    p2 = Packet(dequantise(0b10100101, LIM.v_max, 8), 0.0)
    b2 = encode_paper(p2, LIM)[:32].tolist()
    assert b2 == [1] * 5 + [0] * 5 + [1] * 5 + [0] * 5 + [0] * 3 + [1] * 3 + [0] * 3 + [1] * 3


def test_paper_majority_vote_corrects_minority_flips():
    p = Packet(0.123, -0.0456)
    bits = encode_paper(p, LIM)
    bits[[0, 1, 20, 23, 33, 34, 52]] ^= 1  # at most 2 of 5 / 1 of 3 per group
    got = decode_paper(bits, LIM)
    assert got.seq is None
    assert abs(got.v - p.v) <= LIM.v_max / 255
    assert abs(got.omega - p.omega) <= LIM.omega_max / 255


def test_packet_checks():
    with pytest.raises(InputError, match="outside"):
        Packet(0.7, 0.0, 1).check(LIM, Mode.DEFAULT)
    with pytest.raises(InputError, match="seq"):
        Packet(0.1, 0.0, 4096).check(LIM, Mode.DEFAULT)
    with pytest.raises(InputError, match="finite"):
        Packet(float("nan"), 0.0, 1).check(LIM, Mode.DEFAULT)
    Packet(0.1, 0.0, None).check(LIM, Mode.PAPER)
    with pytest.raises(InputError, match="mode"):
        Mode.parse("fast")


@pytest.mark.parametrize("sharpen", [0.0, 0.5])
def test_cell_modem_round_trip_and_whitening_balance(sharpen):
    modem = CellModem(12, 8, sharpen=sharpen)
    rng = np.random.default_rng(3)
    zeros = modem.pattern(np.zeros(96, dtype=np.uint8))
    assert 0.35 < (zeros > 0).mean() < 0.65  # whitening: an all-zero packet is not a blank matrix
    for _ in range(20):
        bits = rng.integers(0, 2, 96).astype(np.uint8)
        pat = modem.pattern(bits).astype(float)
        noisy = 40 + pat * 0.6 + rng.normal(0, 8, pat.shape)
        got, conf, spread = modem.demodulate(noisy.ravel())
        assert np.array_equal(got, bits)
        assert conf.shape == (12,) and 130 < spread < 175 * (1 + 2 * sharpen)
        assert conf.min() > 0.15


def test_fft_modem_round_trip_under_blur_and_gain():
    modem = FftModem()
    rng = np.random.default_rng(4)
    for _ in range(20):
        bits = rng.integers(0, 2, 64).astype(np.uint8)
        pat = modem.pattern(bits).astype(float)
        assert pat.min() == 0 or pat.max() == 255  # full display range on one side
        # a symmetric (circular) blur scales every bin by a positive factor: signs survive
        blurred = 0.5 * pat + 0.25 * (np.roll(pat, 1, axis=1) + np.roll(pat, -1, axis=1))
        got = modem.demodulate(30 + 0.5 * blurred + rng.normal(0, 2, pat.shape))
        assert np.array_equal(got, bits)


def test_cell_modem_equaliser_undoes_neighbour_blur():
    # each cell leaks 12% of its value into each of its four neighbours: a lone white cell
    # among black ones then looks darker than a black cell among white ones
    rng = np.random.default_rng(9)
    plain, sharp = CellModem(12, 8, sharpen=0.0), CellModem(12, 8, sharpen=0.5)
    plain_errors = 0
    for _ in range(50):
        bits = rng.integers(0, 2, 96).astype(np.uint8)
        grid = plain.pattern(bits).astype(float)
        pad = np.pad(grid, 1)
        seen = 0.52 * grid + 0.12 * (pad[:-2, 1:-1] + pad[2:, 1:-1] + pad[1:-1, :-2] + pad[1:-1, 2:])
        plain_errors += int((plain.demodulate(seen.ravel())[0] != bits).sum())
        assert np.array_equal(sharp.demodulate(seen.ravel())[0], bits)
    assert plain_errors > 0


@pytest.mark.parametrize("accel", [(-1, 0), (0, 1), (1, -1), (-1, -1)])
def test_acceleration_state_round_trip(accel):
    p = Packet(0.2, -0.1, 33, accel)
    got = decode_default(encode_default(p, LIM), None, LIM)
    assert got.accel == accel and got.seq == 33


def test_invalid_acceleration_code_is_rejected():
    bits = encode_default(Packet(0.2, -0.1, 33), LIM)
    payload = bytearray(np.packbits(bits[:40]).tobytes())
    payload[4] |= 0b1000  # a_v = 0b10, no valid state
    info = bytes(payload) + crc24(bytes(payload)).to_bytes(3, "big")
    import reedsolo

    coded = bytes(reedsolo.RSCodec(4, nsize=12).encode(info))
    with pytest.raises(DecodeError, match="acceleration"):
        decode_default(np.unpackbits(np.frombuffer(coded, np.uint8)), None, LIM)
    with pytest.raises(InputError, match="accel"):
        Packet(0.1, 0.0, 1, (2, 0)).check(LIM, Mode.DEFAULT)
