"""The fleet bench's verdict on which resource ran out (pure functions: no processes started)."""

from __future__ import annotations

from offboard.commands.bench_fleet import limit_verdict, machine_shares


def _ticks(idle, steal, busy):
    return {"user": busy, "nice": 0, "system": 0, "idle": idle, "iowait": 0, "irq": 0, "softirq": 0, "steal": steal}


def test_machine_shares_are_percent_of_all_ticks_between_samples():
    shares = machine_shares(_ticks(100, 10, 1000), _ticks(110, 30, 1170))   # 200 ticks: 10 idle, 20 stolen
    assert shares == {"idle": 5.0, "steal": 10.0}
    assert machine_shares(None, _ticks(0, 0, 0)) is None


def test_verdict_names_cpu_when_no_idle_time_was_left_and_says_plants_starved():
    pairs = [{"telemetry_age_p99_ms": 900.0, "stop_reason": "link_lost"},
             {"telemetry_age_p99_ms": 70.0, "stop_reason": "completed"}]
    text = limit_verdict({"pairs": pairs, "machine_pct": {"idle": 0.5, "steal": 8.0}})
    assert text.startswith("limit: CPU") and "plants starved" in text and "1 of 2 pairs did not complete" in text
    calm = limit_verdict({"pairs": pairs[1:], "machine_pct": {"idle": 40.0, "steal": 0.0}})
    assert calm.startswith("limit: not CPU") and "starved" not in calm
