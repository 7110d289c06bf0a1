"""The paper's own vehicle file (m100.toml) on a real PX4: the estimators must not cycle against it.

`config/m100.toml` is the DJI Matrice 100 of the paper, not PX4 SIH: it declares no dead time, and
PX4's velocity loop answers ~0.2 s late. Behind that delay adaptive_mod's observer (K_o 6) swings the
command at ~0.5 Hz within the first seconds; the guard (controllers/guard.py) must see it, drop the
estimates and let go of the flag once the command has settled. Needs OFFBOARD_PX4_SITL (skipped with
the reason otherwise); one PX4 boot, a 25 s flight, real time: about 50 s.

The flag ends once the next swing is overdue (docs/autopilots.md section 4), so a flagged stretch
lasts about a second; a flag held until the swing counter's max_half_period_s runs out fails
LONGEST_FLAG_S. Bounds: 1.7 m after 10 s, a 2.5 s flag, about 2x what these flights show.
"""

from __future__ import annotations

import pytest

from offboard.config import load_config
from tests.autopilots.autopilots import check_flight, px4_sih  # noqa: F401  (module fixture)
from tests.conftest import CONFIG

pytestmark = [pytest.mark.integration, pytest.mark.slow]

VEHICLE = CONFIG / "m100.toml"
DURATION_S = 25.0
RMSE_MAX_M = 1.7
LONGEST_FLAG_S = 2.5


def test_adaptive_mod_with_the_m100_file_never_cycles_long_on_real_px4(px4_sih, spawn, tmp_path):  # noqa: F811
    report = tmp_path / "report"
    run = spawn(
        "offboard.cli",
        "run",
        "--instance",
        str(px4_sih.instance),
        "--config",
        str(VEHICLE),
        "--controller",
        "adaptive_mod",
        "--duration",
        str(DURATION_S),
        "--telemetry",
        "off",
        "--no-figures",
        "--report",
        str(report),
        *px4_sih.arm_flags,
    )
    rc = run.wait(timeout=150)
    out = run.output()
    assert rc == 0, out + px4_sih.log()[-3000:]
    assert "below the safe altitude 2.5 m: lifted by 1.5 m" in out, out  # the paper's 1 m start, raised
    r = check_flight(
        report, "adaptive_mod", DURATION_S, RMSE_MAX_M, "real PX4, m100.toml", load_config(VEHICLE).controller.mu_max
    )
    assert r["guard"]["longest_cycle_s"] <= LONGEST_FLAG_S, r["guard"]
