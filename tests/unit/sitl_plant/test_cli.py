import socket

import pytest

from sitl_plant import cli
from tests.conftest import CONFIG


def test_bad_files_exit_2(capsys, tmp_path):
    assert cli.main(["--config", str(tmp_path / "missing.toml")]) == 2
    assert "missing.toml" in capsys.readouterr().err
    assert cli.main(["--scenario", str(CONFIG / "m100.toml")]) == 2  # not a scenario: names the key
    assert "duration_s" in capsys.readouterr().err


def test_physics_rate_below_200_hz_refused(capsys):
    assert cli.main(["--physics-hz", "100"]) == 2


def test_port_in_use_exit_2(capsys):
    busy = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    busy.bind(("127.0.0.1", 0))
    inst = busy.getsockname()[1] - 14580
    try:
        if inst < 0:
            pytest.skip("ephemeral port below 14580")
        assert cli.main(["--instance", str(inst), "--bind", "127.0.0.1"]) == 2
        assert "cannot open socket" in capsys.readouterr().err
    finally:
        busy.close()


def test_runs_for_a_duration_and_prints_counters(capsys, free_instance):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        gcs = s.getsockname()[1]
    # speedup makes 2 s of sim short
    assert (
        cli.main(
            [
                "--instance",
                str(free_instance()),
                "--bind",
                "127.0.0.1",
                "--gcs-target",
                f"127.0.0.1:{gcs}",
                "--speedup",
                "10",
                "--duration",
                "2",
            ]
        )
        == 0
    )
    err = capsys.readouterr().err
    assert '"state_finite": true' in err and '"sim_time_s": 2.0' in err


def test_no_gcs_runs_without_the_gcs_link(capsys, free_instance):
    assert (
        cli.main(
            [
                "--instance",
                str(free_instance()),
                "--bind",
                "127.0.0.1",
                "--no-gcs",
                "--speedup",
                "10",
                "--duration",
                "1",
            ]
        )
        == 0
    )
    out, err = capsys.readouterr()
    assert "listening on onboard" in out and "gcs" not in out.split("listening on")[1]
    assert '"sent": {"onboard":' in err and '"gcs"' not in err


def test_sitl_plant_never_imports_offboard():
    import subprocess
    import sys

    code = (
        "import sys, sitl_plant.cli, sitl_plant.loop; "
        "bad = [m for m in sys.modules if m == 'offboard' or m.startswith('offboard.')]; "
        "sys.exit(1 if bad else 0)"
    )
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0  # the contract is the wire
