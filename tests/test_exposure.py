"""The follower's exposure control: metering on the screen, the lock, the bracket, bad input."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from oisac.errors import InputError
from oisac.experiments.wild_point import exposed, reported_exposure
from oisac.link.images import GrayFrame
from oisac.link.packet import Packet
from oisac.link.receiver import Receiver
from oisac.link.transmitter import FrameRenderer
from oisac.sensing.exposure import ExposureControl, ExposureParams, ExposureRequest
from oisac.sim.wild import WildCamera, WildConditions, WildPose

POINTS = np.array([[200.0, 150.0], [440.0, 150.0], [200.0, 330.0], [440.0, 330.0]])  # A, B, C, D


def _image(screen: int, bright: int, bright_share: float = 0.05) -> np.ndarray:
    """A grey room (level 60) with a screen at POINTS: ``screen`` grey, its top rows ``bright``."""
    img = np.full((480, 640), 60, np.uint8)
    img[150:331, 200:441] = screen
    rows = max(1, round(181 * bright_share))
    img[150 : 150 + rows, 200:441] = bright
    return img


def test_a_found_screen_gets_the_manual_exposure_that_puts_its_bright_end_on_the_target():
    ctl = ExposureControl()
    assert ctl.request() == ExposureRequest(False, 1.0)  # the camera's own auto-exposure at first
    ctl.update(_image(90, 180), POINTS, 40.0, True)  # its 98th percentile is the bright rows: 180
    req = ctl.request()
    assert req.manual and req.value == pytest.approx(40.0 * (200.0 / 180.0) ** 2.2, rel=1e-9)
    assert ctl.locked


def test_a_manual_request_asks_for_at_most_8_ms_and_the_harness_makes_up_the_rest_with_gain():
    ctl = ExposureControl()
    ctl.update(_image(90, 200), POINTS, 5.0, True)  # 5 ms x gain 1: under the 8 ms, all of it time
    assert ctl.request() == ExposureRequest(True, 5.0, 5.0)
    ctl.update(_image(90, 200), POINTS, 100.0, True)
    req = ctl.request()
    assert req == ExposureRequest(True, 100.0, 8.0)
    cond = exposed(WildConditions(), req)  # max gain 16: 8 ms x 12.5
    assert (cond.auto_exposure, cond.exposure_ms, cond.analog_gain) == (False, 8.0, 12.5)
    cond = exposed(WildConditions(), ExposureRequest(True, 200.0, 8.0))  # 8 x 25 is past gain 16
    assert (cond.exposure_ms, cond.analog_gain) == (12.5, 16.0)
    assert exposed(WildConditions(), ExposureRequest(True, 20.0)).exposure_ms == 20.0  # no time named
    for bad in [(False, 1.0, 5.0), (True, 10.0, 20.0), (True, 10.0, 0.0)]:
        with pytest.raises(InputError, match=r"ExposureRequest\.time_ms"):
            ExposureRequest(*bad)


def test_a_clipped_screen_halves_the_exposure_and_a_dark_one_at_most_doubles_it():
    ctl = ExposureControl()
    ctl.update(_image(120, 255, 0.10), POINTS, 80.0, True)  # 10% of the screen clipped
    assert ctl.request() == ExposureRequest(True, 40.0, 8.0)
    ctl.update(_image(30, 40), POINTS, 40.0, True)  # (200 / 40)^2.2 = 34: capped at 2x
    assert ctl.request() == ExposureRequest(True, 80.0, 8.0)
    img = _image(30, 249, 0.05)
    img[150:152, 200:441] = 255  # 1.1% clipped: under 2%, metered on its bright end (249)
    ctl.update(img, POINTS, 10.0, True)
    assert ctl.request().value == pytest.approx(10.0 * (200.0 / 249.0) ** 2.2, rel=1e-9)


def test_without_a_screen_the_bracket_runs_in_turn_and_the_lock_outlives_the_screen_by_its_hold():
    params = ExposureParams(hold_frames=3, bracket=(1.0, 0.25, 1.0, 2.5))
    ctl = ExposureControl(params)
    img = _image(90, 180)
    seen = []
    for _ in range(5):
        seen.append(ctl.request().value)
        ctl.update(img, None, 50.0, False)
    assert seen == [1.0, 0.25, 1.0, 2.5, 1.0]
    ctl.update(img, POINTS, 50.0, True)
    held = ctl.request()
    for _ in range(2):  # the next two images without the screen keep the lock: 3 taken with it
        ctl.update(img, None, 50.0, False)
        assert ctl.request() == held
    ctl.update(img, None, 50.0, False)  # the third in a row gives the exposure back to the camera
    assert ctl.request() == ExposureRequest(False, 1.0) and not ctl.locked
    ctl.update(img, POINTS, 50.0, True)
    ctl.reset()
    assert not ctl.locked and ctl.request() == ExposureRequest(False, 1.0)


def test_a_screen_found_but_not_decoded_steers_the_exposure_only_once_nothing_decodes():
    ctl = ExposureControl(ExposureParams(hold_frames=2))
    ctl.update(_image(90, 180), None, 40.0, False)
    ctl.update(_image(90, 180), POINTS, 40.0, False)  # nothing decoded yet: a found screen is metered
    assert ctl.request().value == pytest.approx(40.0 * (200.0 / 180.0) ** 2.2, rel=1e-9)
    ctl.update(_image(90, 200), POINTS, 40.0, True)  # the leader decodes: exposure 40 held
    assert ctl.request() == ExposureRequest(True, 40.0, 8.0)
    poster = _image(30, 60)  # a dark look-alike found, not decoded: it does not steer
    ctl.update(poster, POINTS, 40.0, False)
    assert ctl.request() == ExposureRequest(True, 40.0, 8.0)
    ctl.update(poster, POINTS, 40.0, False)  # the second image in a row without a packet: metered
    assert ctl.request() == ExposureRequest(True, 80.0, 8.0)


def test_a_screen_too_small_or_outside_the_image_leaves_the_exposure_as_it_is():
    ctl = ExposureControl()
    ctl.update(_image(90, 180), POINTS, 40.0, True)
    held = ctl.request()
    tiny = np.array([[10.0, 10.0], [12.0, 10.0], [10.0, 12.0], [12.0, 12.0]])
    ctl.update(_image(90, 180), tiny, 40.0, True)
    assert ctl.request() == held
    ctl.update(_image(90, 180), POINTS + 2000.0, 40.0, True)
    assert ctl.request() == held


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"target_level": 300.0}, "target_level"),
        ({"clip_step": 1.0}, "clip_step"),
        ({"max_step": 1.0}, "max_step"),
        ({"bracket": ()}, "bracket"),
        ({"bracket": (1.0, float("nan"))}, "bracket"),
        ({"hold_frames": -1}, "hold_frames"),
        ({"gamma": True}, "gamma"),
    ],
)
def test_bad_parameters_are_refused_in_one_line_naming_the_field(kwargs, name):
    with pytest.raises(InputError, match=f"ExposureParams.{name}") as err:
        ExposureParams(**kwargs)
    assert "\n" not in str(err.value)


def test_bad_updates_are_refused_in_one_line():
    ctl = ExposureControl()
    img = _image(90, 180)
    for args, words in [
        ((img.astype(np.float32), POINTS, 1.0, True), "uint8 grey image"),
        ((img[:0], POINTS, 1.0, True), "non-empty"),
        ((img, POINTS, 1.0, "yes"), "decoded must be True or False"),
        ((img, POINTS, 0.0, True), "exposure must be a positive finite number"),
        ((img, POINTS, float("inf"), True), "finite"),
        ((img, POINTS[:3], 1.0, True), "(4, 2)"),
        ((img, np.full((4, 2), np.nan), 1.0, False), "finite (4, 2)"),
    ]:
        with pytest.raises(InputError, match=words.replace("(", r"\(").replace(")", r"\)")):
            ctl.update(*args)


def _dim_room_clip(control: ExposureControl | None) -> tuple[list[bool], float]:
    """12 frames of a 1.25 m screen in a 32 lux room, metered by the camera or by ``control``.

    The room's conditions are those of a clip the wild harness lost whole (seed 2, 1.0 m): a
    shelf behind, no bezel, a glossy panel with a lamp's reflection, 4 px motion blur, JPEG 46.
    """
    cond = WildConditions(
        background_kind="shelf",
        scene_seed=950644667,
        room_lux=32.0,
        panel_nits=232.0,
        contrast_ratio=986.0,
        bleed=0.36,
        glossy=True,
        reflections=1,
        bezel_kind="none",
        bezel_m=0.0,
        defocus_px=1.16,
        motion_px=4.3,
        ae_centre_weight=0.6,
        jpeg_quality=46,
        window_cover=0.52,
        bayer="BGGR",
        demosaic="VNG",
    )
    camera, rx, tx = WildCamera(np.random.default_rng(5)), Receiver(), FrameRenderer()
    got, used = [], 0.0
    for i in range(12):
        c = exposed(cond, control.request()) if control is not None else cond
        shot = camera.capture(tx.render(Packet(0.1, 0.0, i)), WildPose(1.25, 0.03, 0.0, height=0.08), c)
        result = rx.receive(shot.image)
        used = reported_exposure(shot)
        if control is not None:
            control.update(GrayFrame(shot.image).full(), result.points, used, result.packet is not None)
        got.append(result.packet is not None and result.packet.seq == i)
    return got, used


def test_in_a_dim_room_the_camera_clips_the_screen_and_metering_on_the_screen_reads_it():
    by_camera, camera_exposure = _dim_room_clip(None)
    assert sum(by_camera) <= 2  # the room's metering: about 110 ms x gain, the screen blown out
    by_screen, screen_exposure = _dim_room_clip(ExposureControl())
    assert not by_screen[0]  # the first image is the camera's own
    assert sum(by_screen[3:]) == 9  # from the bracket's short exposure on, every packet
    assert screen_exposure < camera_exposure / 3


def test_the_wild_harness_runs_with_either_exposure_and_refuses_an_unknown_one(capsys):
    from oisac.experiments import wild_point

    wild_point.main(["--frames", "4", "--seed", "5", "--points", "1.0,0", "--exposure", "screen"])
    out = capsys.readouterr().out
    assert "seed 5, exposure by the screen" in out
    row = next(line for line in out.splitlines() if line.startswith("| 1 | 0 | 4 |"))
    assert int(row.split("|")[4]) == 4  # four frames in view, decoded or not
    with pytest.raises(InputError, match="exposure must be one of camera, screen"):
        wild_point.run_frames("default", 1.0, 0.0, 1, [1], exposure="sun")
    with pytest.raises(SystemExit):
        wild_point.main(["--exposure", "sun"])
    assert "invalid choice: 'sun'" in capsys.readouterr().err


def test_points_far_outside_the_image_leave_the_exposure_alone_without_a_warning():
    ctl = ExposureControl()
    ctl.update(_image(90, 200), POINTS, 40.0, True)
    held = ctl.request()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # (casting them to int32 unclipped warns of invalid values)
        ctl.update(_image(90, 200), POINTS * 1e9, 40.0, True)
    assert ctl.request() == held
