import math

import numpy as np

from offboard.experiment.trace import Trace
from offboard.telemetry import schema
from offboard.telemetry.listener import Event, StepAssembler, tracking_errors
from offboard.telemetry.recording import McapRecorder, read_messages, trace_from_csv, traces_from_recording
from sitl_plant.telemetry import truth_payloads
from tests.unit.telemetry.test_schema import sample


def controller_events(s, stamp, rx, order=None):
    payloads = schema.encode_step(s, stamp)
    topics = order or list(payloads)
    return [
        Event(
            "data",
            schema.key("offboard", s.vehicle_id, t),
            "offboard",
            s.vehicle_id,
            t,
            payloads[t],
            rx,
            raw=schema.dumps(payloads[t]),
        )
        for t in topics
    ]


def truth_events(vid, seq, stamp, d):
    out = []
    for t, p in truth_payloads(vid, seq, seq / 30, stamp, (0, 0, 1, 0), (0, 0, 0, 0), d, 0.1, "OFFBOARD", True).items():
        out.append(Event("data", f"sitl/{vid}/{t}", "sitl", vid, t, p, stamp, raw=schema.dumps(p)))
    return out


def test_assembler_joins_topics_in_any_order_and_attaches_truth():
    asm = StepAssembler()
    for ev in truth_events("v1", 0, 10.0, (0.5, 0, 0, 0)):
        assert asm.feed(ev) is None
    evs = controller_events(
        sample(vehicle_id="v1", seq=3), 10.0, 10.001, order=list(reversed(schema.CONTROLLER_TOPICS))
    )
    outs = [asm.feed(e) for e in evs]
    assert outs[:-1] == [None] * 6
    rec = outs[-1]
    assert rec["seq"] == 3 and rec["truth"]["disturbance"]["d"] == [0.5, 0, 0, 0]
    e_p, e_psi = tracking_errors(rec)
    assert math.isclose(e_p, math.sqrt(3 * 0.1**2), rel_tol=1e-9) and math.isclose(e_psi, 0.1, rel_tol=1e-9)


def test_assembler_keeps_vehicles_apart_and_evicts_incomplete_steps():
    asm = StepAssembler(max_pending=4)
    a = controller_events(sample(vehicle_id="a", seq=1), 0.0, 0.0)
    b = controller_events(sample(vehicle_id="b", seq=1), 0.0, 0.0)
    done = [r for pair in zip(a, b) for r in map(asm.feed, pair) if r]
    assert sorted(r["vehicle_id"] for r in done) == ["a", "b"]
    for seq in range(10, 20):  # only the state topic arrives: never complete
        asm.feed(controller_events(sample(vehicle_id="a", seq=seq), 0.0, 0.0)[0])
    assert asm.incomplete >= 5 and len(asm._pending) <= 5


def test_mcap_round_trip_and_trace_rebuild(tmp_path):
    path = tmp_path / "r.mcap"
    with McapRecorder(path) as rec:
        rec.write(Event("alive", "offboard/v1/alive", "offboard", "v1", "alive", None, 1.0))
        for k in range(30):
            for ev in truth_events("v1", k, 100.0 + k / 30 - 0.001, (0.1 * k, 0, 0, 0)):
                rec.write(ev)
            s = sample(vehicle_id="v1", seq=k, t_s=k / 30, controller="mod")
            for ev in controller_events(s, 100.0 + k / 30, 100.0 + k / 30 + 0.001):
                rec.write(ev)
    msgs = list(read_messages(path))
    assert len(msgs) == 1 + 30 * (2 + 7)
    assert len(traces_from_recording(path)["v1 mod"]) == 30  # no "track" step: all kept
    traces = traces_from_recording(path, phases=None)
    tr = traces["v1 mod"]
    assert len(tr) == 30 and math.isclose(tr.dt, 1 / 30, rel_tol=1e-9)
    # d_true is the truth published just before each step
    np.testing.assert_allclose(tr.array("d_true")[:, 0], 0.1 * np.arange(30), atol=1e-12)
    np.testing.assert_allclose(tr.array("eta")[0], sample().eta, atol=0)


def test_only_tracked_steps_are_kept_when_the_loop_reports_phases(tmp_path):
    path = tmp_path / "p.mcap"
    with McapRecorder(path) as rec:
        for k in range(20):
            status = "climb" if k < 5 else ("track" if k < 15 else "hold")
            for ev in controller_events(sample(vehicle_id="v1", seq=k, t_s=k / 30, status=status), 1.0 + k, 1.0 + k):
                rec.write(ev)
    assert len(traces_from_recording(path)["v1 adaptive_mod"]) == 10
    assert len(traces_from_recording(path, phases=None)["v1 adaptive_mod"]) == 20


def test_report_csv_reads_back(tmp_path):
    tr = Trace("mod", 1 / 30)
    for k in range(5):
        tr.append(k / 30, np.arange(4.0) + k, np.zeros(4), _Fake(), np.ones(4), 1.5)
    tr.write_csv(tmp_path / "mod.csv")
    back = trace_from_csv(tmp_path / "mod.csv")
    np.testing.assert_allclose(back.array("eta"), tr.array("eta"), rtol=1e-5)  # CSV keeps 6 significant digits
    assert back.rows["fallback"] == tr.rows["fallback"] and len(back) == 5


class _Fake:
    eta_ref = np.ones(4)
    mu = mu_nmpc = np.ones(4) * 0.5
    mu_adaptive = d_hat_observer = d_hat_adaptive = np.zeros(4)
    solve_ms, iterations, ok, fallback = 2.0, 3, True, "none"
