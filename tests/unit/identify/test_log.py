"""Bad logs give one clear error naming the file and the problem (and the CLI exits 2)."""

import numpy as np
import pytest

from offboard.cli import main as cli_main
from offboard.controllers.stack import Fallback
from offboard.experiment.trace import Trace
from offboard.identify import LogError, load_flight_log


class _Step:
    def __init__(self, mu, eta_ref):
        self.mu = self.mu_nmpc = mu
        self.mu_adaptive = self.d_hat_observer = self.d_hat_adaptive = np.zeros(4)
        self.eta_ref = eta_ref
        self.solve_ms, self.iterations, self.ok, self.fallback = 1.0, 3, True, Fallback.NONE


@pytest.fixture
def good_csv(tmp_path):
    """A short valid Trace CSV written by the real Trace writer."""
    tr = Trace("nominal", 1 / 30)
    for k in range(120):
        t = k / 30
        s = np.sin([t, 1.3 * t, 1.7 * t, 2.1 * t])
        tr.append(t, np.r_[s[:3], 0.5 * s[3]], 0.5 * s, _Step(0.4 * s, np.zeros(4)), np.zeros(4), 1.0)
    path = tmp_path / "nominal.csv"
    tr.write_csv(path)
    return path


def _edit(path, fn):
    lines = path.read_text().splitlines()
    path.write_text("\n".join(fn(lines)) + "\n")
    return path


def test_good_log_loads(good_csv):
    log = load_flight_log(good_csv)
    assert log.samples == 120 and len(log.segments) == 1
    assert log.dt_s == pytest.approx(1 / 30, rel=1e-3)


def _col(lines, name):
    return lines[0].split(",").index(name)


def _set(lines, row, name, value):
    cells = lines[row].split(",")
    cells[_col(lines, name)] = value
    lines[row] = ",".join(cells)
    return lines


@pytest.mark.parametrize(
    "edit, problem",
    [
        (lambda ls: [ls[0].replace("mu_mu_z,", "mu_mu_zz,")] + ls[1:], "missing column mu_mu_z"),
        (lambda ls: [ls[0].replace("nu_w,", "nu_w_deg_s,")] + ls[1:], "column 'nu_w_deg_s': carries the unit"),
        (lambda ls: [ls[0].replace("eta_psi,", "eta_psi_deg,")] + ls[1:], "column 'eta_psi_deg'"),
        (lambda ls: ["# units: t=s eta_psi=deg nu_w=rad/s"] + ls, "units header: eta_psi is in 'deg'"),
        (lambda ls: ["# units: t=ms"] + ls, "units header: t is in 'ms'"),
        (lambda ls: _set(ls, 40, "nu_un", "nan"), "row(s) with NaN/inf in nu_un (lines 41)"),
        (lambda ls: _set(ls, 50, "t", "0.5"), "time is not strictly increasing"),
        (lambda ls: _set(ls, 30, "mu_mu_yaw", "fast"), "line 31: column mu_mu_yaw: not a number"),
        (lambda ls: ls[:30], "only 29 samples"),
        (lambda ls: ls[:1], "only 0 samples"),
    ],
)
def test_bad_log_names_the_problem(good_csv, edit, problem):
    _edit(good_csv, edit)
    with pytest.raises(LogError) as err:
        load_flight_log(good_csv)
    assert str(good_csv) in str(err.value) and problem in str(err.value)


def test_yaw_in_degrees_is_caught(good_csv):
    lines = good_csv.read_text().splitlines()
    i = _col(lines, "eta_psi")
    out = [lines[0]]
    for ln in lines[1:]:
        cells = ln.split(",")
        cells[i] = f"{float(cells[i]) * 57.3 + 30:.3f}"
        out.append(",".join(cells))
    good_csv.write_text("\n".join(out) + "\n")
    with pytest.raises(LogError, match="faster than nu_w says: yaw looks like degrees"):
        load_flight_log(good_csv)


def test_missing_file_and_cli_exit_code(tmp_path, capsys):
    with pytest.raises(LogError, match="file not found"):
        load_flight_log(tmp_path / "nope.csv")
    assert cli_main(["identify", str(tmp_path / "nope.csv"), "--out", str(tmp_path / "x.toml")]) == 2
    err = capsys.readouterr().err
    assert "nope.csv: file not found" in err and "Traceback" not in err


def test_gap_splits_the_log_into_segments(good_csv):
    lines = good_csv.read_text().splitlines()
    i = _col(lines, "t")
    out = [lines[0]]
    for ln in lines[1:]:
        cells = ln.split(",")
        t = float(cells[i])
        cells[i] = f"{t + (2.0 if t > 2.0 else 0.0):.4f}"
        out.append(",".join(cells))
    good_csv.write_text("\n".join(out) + "\n")
    log = load_flight_log(good_csv)
    assert len(log.segments) == 2 and "gap" in log.notes[0]
