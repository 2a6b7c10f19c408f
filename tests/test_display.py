import numpy as np
import pytest

from oisac.errors import InputError
from oisac.sim.display import DisplayPipeline, DisplaySettings


def _mean_delay(settings: DisplaySettings, seconds: float = 120.0) -> tuple[float, DisplayPipeline]:
    p = DisplayPipeline(settings)
    for k in range(int(seconds * settings.f_pub)):
        p.publish(k / settings.f_pub, 0.1, 0.0)
    d = np.array(p.delays[len(p.delays) // 4 :])  # steady state
    return float(d.mean()), p


def test_slow_publisher_is_shown_after_exactly_t_tx():
    _, p = _mean_delay(DisplaySettings(f_pub=10.0, t_tx=0.06, queue_size=5))
    assert p.dropped == 0
    assert np.allclose(p.delays, 0.06)


@pytest.mark.parametrize("n", [1, 10, 20, 50])
def test_backlog_delay_matches_the_batch_closed_form(n):
    # each read keeps the last n messages (published 1/f_pub apart) and renders them in turn
    s = DisplaySettings(f_pub=20.0, t_tx=0.06, queue_size=n)
    mean, p = _mean_delay(s)
    expected = (n + 1) / 2 * s.t_tx + (n - 1) / 2 / s.f_pub
    assert expected <= mean <= expected + 1 / s.f_pub
    assert p.dropped > 0


def test_shown_message_is_the_latest_rendered():
    p = DisplayPipeline(DisplaySettings(f_pub=20.0, t_tx=0.06, queue_size=1))
    assert p.shown(0.0) is None
    p.publish(0.0, 0.1, 0.0)
    p.publish(0.05, 0.2, 0.0)
    assert p.shown(0.059) is None
    first = p.shown(0.06)
    assert first is not None and first.v == 0.1
    second = p.shown(0.121)
    assert second is not None and second.v == 0.2


def test_bad_settings_and_time_order():
    with pytest.raises(InputError, match="queue_size"):
        DisplaySettings(queue_size=0)
    with pytest.raises(InputError, match="t_tx"):
        DisplaySettings(t_tx=-1.0)
    p = DisplayPipeline()
    p.publish(1.0, 0.0, 0.0)
    with pytest.raises(InputError, match="backwards"):
        p.publish(0.5, 0.0, 0.0)
