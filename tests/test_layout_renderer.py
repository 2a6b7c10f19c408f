import numpy as np
import pytest

from oisac.errors import InputError
from oisac.link.layout import ScreenLayout
from oisac.link.packet import Packet
from oisac.link.transmitter import FrameRenderer


@pytest.mark.parametrize(
    "lay, l1, l2", [(ScreenLayout.paper(), 0.232, 0.145), (ScreenLayout(), 0.2474, 0.10756)]
)
def test_marker_centres_form_the_l1_l2_rectangle(lay, l1, l2):
    c = lay.marker_centres_px
    pitch = lay.pitch_x_m
    assert np.allclose((c[1] - c[0])[0] * pitch, l1)
    assert np.allclose((c[2] - c[0])[1] * lay.pitch_y_m, l2)
    assert np.allclose(c.mean(axis=0), [960, 540])
    # A top-left, B top-right, C bottom-left, D bottom-right
    assert c[0, 0] < c[1, 0] and c[0, 1] < c[2, 1] and c[3, 0] > c[2, 0]


def test_layout_rejects_markers_that_do_not_fit():
    with pytest.raises(InputError, match="do not fit"):
        ScreenLayout(marker_h_px=400)
    with pytest.raises(InputError, match="odd"):
        ScreenLayout(stripes_long=14)
    with pytest.raises(InputError, match="square"):
        ScreenLayout(width_m=0.5)


@pytest.mark.parametrize("mode", ["paper", "default"])
def test_rendered_frame_structure(mode):
    r = FrameRenderer(mode=mode)
    img = r.render(Packet(0.3, 0.1, 5 if mode == "default" else None))
    lay = r.layout
    assert img.shape == (1080, 1920) and img.dtype == np.uint8
    mod = lay.module_x_px
    for cx, cy in lay.marker_centres_px:
        x, y = int(cx), int(cy)
        assert img[y, x] == 255  # white centre
        assert img[y, int(cx + 1.5 * mod)] == 0  # black ring
        assert img[y, int(cx + 2.5 * mod)] == 255  # outer white ring
    # stripes alternate on every striped edge (A-B in paper mode, A-C in default mode)
    i, j, count = lay.edges[0]
    a, b = lay.marker_centres_px[i], lay.marker_centres_px[j]
    fr = lay.stripe_fractions(count, float(np.hypot(*(b - a))), horizontal=mode == "paper")[1:-1]
    vals = [img[int(a[1] + f * (b[1] - a[1])), int(a[0] + f * (b[0] - a[0]))] for f in fr]
    assert vals == [255 if k % 2 == 0 else 0 for k in range(count)]
    assert (lay.stripes_long, count) == ((15, 15) if mode == "paper" else (0, 1))
    if mode == "default":  # its own quiet zone: black between every marker and the panel edge
        q = int(lay.quiet_modules * lay.module_y_px)
        assert img[:q].max() == 0 and img[-q:].max() == 0
        qx = int(lay.quiet_modules * lay.module_x_px)
        assert img[:, :qx].max() == 0 and img[:, -qx:].max() == 0


def test_default_frame_cells_carry_the_coded_bits():
    r = FrameRenderer(mode="default")
    p = Packet(-0.5, 0.2, 4095)
    img = r.render(p)
    centres = r.layout.cell_centres_px()
    samples = img[centres[:, 1].astype(int), centres[:, 0].astype(int)].astype(float)
    from oisac.link.codec import encode_default

    assert r.layout.copies == 2
    for copy in samples.reshape(r.layout.copies, -1):  # each copy carries the whole packet
        bits, _, _ = r.cell_modem.demodulate(copy)
        assert np.array_equal(bits, encode_default(p, r.limits))


def test_render_into_buffer_and_static_parts_unchanged():
    r = FrameRenderer()
    buf = np.zeros((1080, 1920), np.uint8)
    out = r.render(Packet(0.1, 0.0, 1), out=buf)
    assert out is buf
    assert not r.static_frame.flags.writeable
    x0, y0, x1, y1 = (int(round(v)) for v in r.layout.data_rect_px)
    mask = np.ones_like(buf, bool)
    mask[y0:y1, x0:x1] = False
    assert np.array_equal(buf[mask], r.static_frame[mask])
    with pytest.raises(InputError):
        r.render(Packet(0.1, 0.0, 1), out=np.zeros((10, 10), np.uint8))
    with pytest.raises(InputError, match="seq"):
        r.render(Packet(0.1, 0.0, None))


@pytest.mark.parametrize("mode", ["paper", "default"])
def test_the_data_area_is_scaled_as_opencv_nearest_does_to_the_bit(mode):
    import cv2

    from oisac.link.transmitter import _nearest

    tx = FrameRenderer(mode=mode)
    matrix = tx.data_matrix(Packet(0.3, -0.1, 7 if mode == "default" else None))
    x0, y0, x1, y1 = (round(v) for v in tx.layout.data_rect_px)
    for size in ((x1 - x0, y1 - y0), (x1 - x0 - 7, y1 - y0 + 3)):  # the layout's and an uneven one
        expected = cv2.resize(matrix, size, interpolation=cv2.INTER_NEAREST)
        assert np.array_equal(_nearest(matrix, size), expected)
