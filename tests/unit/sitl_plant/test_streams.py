import pytest

from sitl_plant.streams import RateScheduler


def _count(s: RateScheduler, seconds: float, dt: float) -> dict[int, int]:
    counts: dict[int, int] = {}
    t = 0.0
    while t < seconds:
        for m in s.due(t):
            counts[m] = counts.get(m, 0) + 1
        t += dt
    return counts


def test_rates_exact_on_a_grid_even_with_jittery_wakes():
    s = RateScheduler({1: 30.0, 2: 50.0, 3: 0.5})
    counts = _count(s, 10.0, 0.007)  # wakes every 7 ms, not a multiple of any period
    assert counts[1] == pytest.approx(300, abs=1) and counts[2] == pytest.approx(500, abs=1)
    assert counts[3] == 5


def test_set_message_interval_semantics():
    s = RateScheduler({1: 30.0})
    assert s.set_interval_us(1, 100000, 0.0) and s.rate_hz(1) == pytest.approx(10.0)
    s.set_interval_us(1, -1, 0.0)
    assert s.rate_hz(1) == 0.0 and s.due(5.0) == []
    s.set_interval_us(1, 0, 0.0)  # 0: back to the default
    assert s.rate_hz(1) == pytest.approx(30.0)
    assert not s.set_interval_us(1, float("nan"), 0.0)


def test_late_loop_skips_ahead_instead_of_bursting():
    s = RateScheduler({1: 50.0})
    s.due(0.0)
    assert s.due(10.0) == [1] and s.due(10.0) == []


def test_streams_started_apart_share_their_instants_on_one_grid():
    s = RateScheduler({1: 10.0, 2: 5.0})
    s.set_rate(3, 50.0, 3.2371)  # started later, at an odd time: due at once, then on the grid
    s.set_rate(4, 50.0, 4.0123)
    instants: dict[int, set] = {}
    t = 0.0
    while t < 10.0:
        for m in s.due(t):
            instants.setdefault(m, set()).add(round(t, 9))
        t = s.next_due()
    on_grid = {m: {x for x in v if x > 5.0} for m, v in instants.items()}
    assert on_grid[1] <= on_grid[3] and on_grid[2] <= on_grid[3] and on_grid[3] == on_grid[4]
    assert len(on_grid[3]) == pytest.approx(250, abs=1) and len(on_grid[1]) == pytest.approx(50, abs=1)
