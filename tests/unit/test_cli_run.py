"""`offboard run` argument handling (no network: the errors come before any socket)."""

import pytest

from offboard.cli import SUBCOMMANDS, build_parser, main


def test_run_is_a_subcommand_with_the_issue_options():
    assert "run" in SUBCOMMANDS
    args = build_parser().parse_args(["run"])
    assert args.connect is None and args.instance == 0 and args.autopilot == "auto"
    assert args.controller == "adaptive_mod" and args.speedup == 1.0 and not args.land
    assert not args.arm and not args.takeover and args.max_start_distance == 10.0 and args.stale_limit == 2.0
    args = build_parser().parse_args(
        [
            "run",
            "--connect",
            "tcp:127.0.0.1:5760",
            "--autopilot",
            "ardupilot",
            "--controller",
            "mod",
            "--duration",
            "5",
            "--takeoff-alt",
            "3",
            "--land",
            "--vehicle-id",
            "uav7",
            "--instance",
            "2",
            "--speedup",
            "4",
        ]
    )
    assert (args.connect, args.takeoff_alt, args.vehicle_id, args.speedup) == ("tcp:127.0.0.1:5760", 3.0, "uav7", 4.0)


@pytest.mark.parametrize(
    "argv,needle",
    [
        (["--takeoff-alt", "0"], "--takeoff-alt"),
        (["--duration", "-1"], "--duration"),
        (["--speedup", "nan"], "--speedup"),
        (["--scenario", "/nonexistent.toml"], "nonexistent"),
        (["--max-start-distance", "0"], "--max-start-distance"),
        (["--stale-limit", "-2"], "--stale-limit"),
        (["--ready-timeout", "inf"], "--ready-timeout"),
        (["--min-altitude", "-1"], "--min-altitude"),
        (["--min-altitude", "1.5"], "below the minimum altitude 1.5 m (--min-altitude)"),  # the paper starts at 1 m
        (
            [
                "--min-altitude",
                "0.5",
                "--takeoff-alt",
                "0.6",
                "--scenario",
                "config/scenarios/hover.toml",
                "--min-altitude",
                "0.8",
            ],
            "--takeoff-alt: 0.6 m is below the minimum altitude 0.8 m",
        ),
    ],
)
def test_bad_arguments_exit_2_naming_the_option(argv, needle, capsys):
    assert main(["run", *argv]) == 2
    assert needle in capsys.readouterr().err


def test_bad_url_exits_2(capsys):
    assert main(["run", "--connect", "bogus", "--duration", "1"]) == 2
    err = capsys.readouterr().err
    assert "--connect" in err and "bogus" in err and "udpin:HOST:PORT" in err


def test_log_lines_survive_a_closed_stdout():
    """A reader that goes away (`offboard run | head -1`) must not end the flight nor the exit status."""
    import os
    import subprocess
    import sys

    code = (
        "from offboard.commands.run import _print_line\n"
        "for i in range(20000): _print_line(f'line {i} ' + 'x' * 60)\n"
        "print('done', file=__import__('sys').stderr)\n"
    )
    r, w = os.pipe()
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=w, stderr=subprocess.PIPE)
    os.close(w)
    os.read(r, 100)
    os.close(r)  # the reader leaves after the first line
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err.decode()
    assert b"done" in err and b"BrokenPipe" not in err and b"Exception ignored" not in err
