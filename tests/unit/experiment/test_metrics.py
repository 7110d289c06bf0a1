"""Chatter metrics: a bang-bang limit cycle is found at its frequency; a smooth command is not."""

import numpy as np

from offboard.experiment.metrics import chatter, percentiles

DT = 1 / 30


def test_limit_cycle_between_bounds_is_detected_at_its_frequency():
    t = np.arange(0, 60, DT)
    mu = np.zeros((t.size, 4))
    mu[:, 0] = 4.0 * np.sign(np.sin(2 * np.pi * 0.4 * t))  # 0.4 Hz, at the bound
    mu[:, 1] = 0.5 * np.sin(0.12 * t)  # the reference's own pace
    out = chatter(mu, (4, 4, 5, 3), DT)
    assert out["at_bound_fraction"][0] > 0.95 and out["at_bound_fraction"][1] == 0
    assert abs(out["limit_cycle_hz"][0] - 0.4) < 0.02
    assert out["limit_cycle_hz"][1] is None and out["limit_cycle_hz"][2] is None
    assert out["rms_step_change"][0] > 1.0 > out["rms_step_change"][1]


def test_percentiles_ignore_non_finite():
    p = percentiles([1.0, 2.0, np.nan, 3.0])
    assert p["median"] == 2.0 and p["max"] == 3.0


def test_spooled_trace_keeps_no_rows_in_memory_and_reads_back_the_same(tmp_path):
    from types import SimpleNamespace

    from offboard.experiment.trace import Trace

    def step(k):
        v = np.full(4, 0.1 * k)
        return SimpleNamespace(
            eta_ref=v,
            mu=v,
            mu_nmpc=v,
            mu_adaptive=v,
            d_hat_observer=v,
            d_hat_adaptive=v,
            xi_hat=np.full(12, 0.01 * k),
            solve_ms=0.5,
            iterations=1,
            ok=k != 3,
            fallback="none",
        )

    spooled = Trace("adaptive_mod", DT, spool=tmp_path / "r" / "adaptive_mod.csv.part")
    plain = Trace("adaptive_mod", DT)
    for k in range(100):
        for tr in (spooled, plain):
            tr.append(k * DT, np.full(4, k), np.full(4, -k), step(k), None, 1.0)
    assert len(spooled) == 100 and spooled._rows["t"] == []  # nothing held while flying
    import time

    deadline = time.monotonic() + 10.0  # the spool's thread writes it
    while not (tmp_path / "r" / "adaptive_mod.csv.part").exists() and time.monotonic() < deadline:
        time.sleep(0.01)
    assert (tmp_path / "r" / "adaptive_mod.csv.part").exists()
    np.testing.assert_allclose(spooled.array("eta"), plain.array("eta"), rtol=1e-5)
    np.testing.assert_allclose(spooled.array("xi_hat"), plain.array("xi_hat"), rtol=1e-5)
    assert spooled.rows["ok"] == plain.rows["ok"]
    spooled.write_csv(tmp_path / "r" / "adaptive_mod.csv")
    assert not (tmp_path / "r" / "adaptive_mod.csv.part").exists()
    assert len((tmp_path / "r" / "adaptive_mod.csv").read_text().splitlines()) == 101


def test_a_stalled_disk_never_holds_the_control_thread(tmp_path, monkeypatch):
    """The spool's writes wait on a disk that does not answer; append() returns at once and every row
    reaches the file once the disk answers again."""
    import threading
    from pathlib import Path
    from types import SimpleNamespace

    import pytest

    from offboard.experiment.trace import Trace

    z = np.zeros(4)
    step = SimpleNamespace(
        eta_ref=z,
        mu=z,
        mu_nmpc=z,
        mu_adaptive=z,
        d_hat_observer=z,
        d_hat_adaptive=z,
        xi_hat=np.zeros(0),
        solve_ms=0.5,
        iterations=1,
        ok=True,
        fallback="none",
    )
    release = threading.Event()
    writers: set[str] = set()
    real_open = Path.open

    class StalledFile:
        def __init__(self, fh):
            self.fh = fh

        def write(self, text):
            writers.add(threading.current_thread().name)
            release.wait(timeout=2)  # writeback throttling, a hung NFS mount ...
            return self.fh.write(text)

        def flush(self):
            self.fh.flush()

        def close(self):
            self.fh.close()

    def stalled_open(self, mode="r", *args, **kwargs):
        fh = real_open(self, mode, *args, **kwargs)
        return StalledFile(fh) if "w" in mode and self.name.endswith(".part") else fh

    monkeypatch.setattr(Path, "open", stalled_open)
    trace = Trace("adaptive_mod", DT, spool=tmp_path / "adaptive_mod.csv.part")
    for k in range(90):  # 3 s of flight while the disk is stuck
        trace.append(k * DT, np.zeros(4), np.zeros(4), step, None, 1.0)
    assert len(trace) == 90 and not release.is_set()  # all appended, none written yet
    release.set()
    trace.close()
    assert trace.spool_error is None
    assert trace.array("t")[-1] == pytest.approx(89 * DT, abs=1e-3) and len(trace.rows["t"]) == 90
    assert writers == {"trace-spool"}  # never the thread that flies
