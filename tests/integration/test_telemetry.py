"""Telemetry over real zenoh sessions on loopback: real plant, controller, watcher, router processes.

Every zenoh endpoint is a free TCP port picked at run time; every process is bounded in time."""

from __future__ import annotations

import json
import math

import pytest

from offboard.telemetry import schema
from offboard.telemetry.session import ZenohOptions, open_session
from tests.conftest import CONFIG, wait_for
from tests.zenoh_ports import endpoint, free_tcp_port

pytestmark = [pytest.mark.integration, pytest.mark.slow]

HOVER = str(CONFIG / "scenarios" / "hover.toml")
STEP_FIELDS = ("vehicle_id", "seq", "t_s", "stamp_s", "rx_s", *schema.CONTROLLER_TOPICS, "truth")


def plant(spawn, instance: int, *zenoh_args: str):
    return spawn("sitl_plant.cli", "--instance", str(instance), "--scenario", HOVER, "--zenoh", *zenoh_args)


def controller(spawn, instance: int, *zenoh_args: str, controller: str = "mod", duration: str = "2"):
    return spawn(
        "offboard.cli",
        "run",
        "--arm",
        "--instance",
        str(instance),
        "--controller",
        controller,
        "--scenario",
        HOVER,
        "--duration",
        duration,
        "--connect-timeout",
        "30",
        *zenoh_args,
    )


def records(proc) -> list[dict]:
    return [json.loads(line) for line in proc.output().splitlines() if line.startswith("{")]


def rate_hz(recs: list[dict]) -> float:
    return (len(recs) - 1) / (recs[-1]["rx_s"] - recs[0]["rx_s"])


def test_plant_controller_and_watcher_as_three_processes(spawn, free_instance):
    inst, port = free_instance(), free_tcp_port()
    ep = endpoint(port)
    pl = plant(spawn, inst, "--zenoh-listen", ep)
    ctl = controller(spawn, inst, "--zenoh-connect", ep)
    watch = spawn("offboard.cli", "watch", "--json", "--count", "60", "--timeout", "40", "--zenoh-connect", ep)
    assert watch.wait(timeout=100) == 0, watch.output()[-2000:]
    recs = records(watch)
    assert len(recs) == 60
    vid = schema.default_vehicle_id(inst)  # run and plant agree without --vehicle-id
    assert {r["vehicle_id"] for r in recs} == {vid}
    for r in recs:
        assert set(STEP_FIELDS) <= set(r)
        assert len(r["state"]["eta"]) == 4 and len(r["reference"]["eta_ref"]) == 4
        assert len(r["command"]["mu"]) == 4 and len(r["estimate/observer"]["d_hat"]) == 4
        assert r["status"]["controller"] == "mod" and r["timing"]["loop_ms"] is not None
    seqs = [r["seq"] for r in recs]
    assert seqs == sorted(seqs) and len(set(seqs)) == 60
    assert rate_hz(recs) >= 28.0, f"{rate_hz(recs):.1f} Hz"
    # ground truth from the plant arrived and belongs to this vehicle
    truth = recs[-1]["truth"]
    assert truth is not None and truth["state"]["vehicle_id"] == vid and len(truth["disturbance"]["d"]) == 4
    # the controller's config queryable answers, over a fourth session
    s = open_session(ZenohOptions(connect=(ep,)))
    try:  # a new session learns the queryable's route a moment after it connects: ask until answered
        replies = wait_for(lambda: list(s.get(f"offboard/{vid}/config", timeout=1.0)), 10.0, interval=0.2)
    finally:
        s.close()
    assert replies, "config queryable did not answer"
    answer = json.loads(replies[0].ok.payload.to_bytes())
    assert answer["config"]["controller"] == "mod" and answer["config"]["vehicle_id"] == vid
    assert answer["status"]["publisher"]["available"] is True
    ctl.stop(), pl.stop()


def test_samples_cross_two_connected_routers(spawn, free_instance):
    inst = free_instance()
    ep_a, ep_b = endpoint(free_tcp_port()), endpoint(free_tcp_port())
    ra = spawn("offboard.cli", "router", "--listen", ep_a)
    assert wait_for(lambda: "listening" in ra.output(), 20), ra.output()
    rb = spawn("offboard.cli", "router", "--listen", ep_b, "--connect", ep_a)
    assert wait_for(lambda: "listening" in rb.output(), 20), rb.output()
    # client mode: they can only talk through their router, as across two machines
    pl = plant(spawn, inst, "--zenoh-connect", ep_a)
    ctl = controller(spawn, inst, "--zenoh-mode", "client", "--zenoh-connect", ep_a)
    watch = spawn(
        "offboard.cli",
        "watch",
        "--json",
        "--count",
        "30",
        "--timeout",
        "90",
        "--zenoh-mode",
        "client",
        "--zenoh-connect",
        ep_b,
    )
    assert watch.wait(timeout=100) == 0, watch.output()[-2000:] + ctl.output()[-2000:]
    recs = records(watch)
    assert len(recs) == 30 and {r["vehicle_id"] for r in recs} == {schema.default_vehicle_id(inst)}
    ctl.stop(), pl.stop(), rb.stop(), ra.stop()


def test_one_watcher_sees_three_vehicles_without_key_clash(spawn, free_instance):
    port = free_tcp_port()
    ep = endpoint(port)
    watch_hub = ["--zenoh-listen", ep]
    insts = [free_instance() for _ in range(3)]
    procs = []
    for inst in insts:
        procs.append(plant(spawn, inst, "--zenoh-connect", ep))
        procs.append(controller(spawn, inst, "--zenoh-connect", ep, controller="nominal", duration="3"))
    controllers = procs[1::2]
    assert wait_for(lambda: all("telemetry: zenoh" in c.output() for c in controllers), 90), [
        c.output()[-500:] for c in controllers
    ]
    watch = spawn("offboard.cli", "watch", "--json", "--count", "270", "--timeout", "60", *watch_hub)
    assert watch.wait(timeout=70) == 0, watch.output()[-2000:]
    recs = records(watch)
    ids = [schema.default_vehicle_id(i) for i in insts]
    assert {r["vehicle_id"] for r in recs} == set(ids)
    for vid in ids:
        mine = [r for r in recs if r["vehicle_id"] == vid]
        assert len(mine) >= 20, (vid, len(mine))
        seqs = [r["seq"] for r in mine]
        assert len(set(seqs)) == len(seqs)  # no other vehicle's steps under this key
        assert all(r["state"]["vehicle_id"] == vid and r["status"]["vehicle_id"] == vid for r in mine)
        with_truth = [r for r in mine if r["truth"]]
        assert with_truth, f"no ground truth from plant {vid}"  # plants re-dial the watcher within 1 s
        assert all(
            r["truth"]["state"]["vehicle_id"] == vid and r["truth"]["disturbance"]["vehicle_id"] == vid
            for r in with_truth
        )
    for p in procs:
        p.stop()


def test_controller_flies_when_zenoh_port_is_in_use(spawn, free_instance):
    inst, port = free_instance(), free_tcp_port()
    holder = open_session(ZenohOptions(listen=(endpoint(port),)))  # someone already has the port
    try:
        pl = spawn("sitl_plant.cli", "--instance", str(inst), "--scenario", HOVER, "--speedup", "3")
        ctl = spawn(
            "offboard.cli",
            "run",
            "--arm",
            "--instance",
            str(inst),
            "--controller",
            "nominal",
            "--scenario",
            HOVER,
            "--duration",
            "1",
            "--speedup",
            "3",
            "--zenoh-listen",
            endpoint(port),
        )
        assert ctl.wait(timeout=90) == 0, ctl.output()[-3000:]
        out = ctl.output()
        assert out.count("telemetry off") == 1  # warned once
        assert "completed" in out
        summary = next(line for line in out.splitlines() if "steps published" in line)
        published, queued = map(int, summary.split("telemetry: ")[1].split(" steps")[0].split("/"))
        assert published == 0 and queued > 30
        assert f"{queued} not published" in summary
        pl.stop()
    finally:
        holder.close()


def test_record_then_plot_rebuilds_traces(spawn, tmp_path):
    """Driver -> record (SIGINT) -> a complete MCAP -> plot renders the figures."""
    import signal

    from mcap.reader import make_reader

    from offboard.telemetry.recording import traces_from_recording

    ep = endpoint(free_tcp_port())
    out = tmp_path / "flight.mcap"
    rec = spawn("offboard.cli", "record", "--out", str(out), "--zenoh-listen", ep)
    assert wait_for(lambda: "recording to" in rec.output(), 20)
    drv = spawn("tests.integration.telemetry_driver", "--vehicle-id", "rec1", "--duration", "2", "--zenoh-connect", ep)
    assert drv.wait(timeout=30) == 0, drv.output()
    rec.stop(signal.SIGINT)
    assert rec.popen.returncode == 0, rec.output()
    with out.open("rb") as fh:
        reader = make_reader(fh, validate_crcs=True)
        summary = reader.get_summary()
        n = sum(1 for _ in reader.iter_messages())  # every chunk readable, CRCs valid
    assert n == summary.statistics.message_count > 0
    topics = {ch.topic for ch in summary.channels.values()}
    assert {f"offboard/rec1/{t}" for t in schema.CONTROLLER_TOPICS} <= topics
    assert all(
        summary.schemas[ch.schema_id].encoding == {"json": "jsonschema", "cdr": "ros2msg"}[ch.message_encoding]
        for ch in summary.channels.values()
        if ch.schema_id
    )  # JSON + the ROS 2 well-known beside
    traces = traces_from_recording(out)
    tr = traces["rec1 mod"]
    assert len(tr) >= 50  # 2 s at 30 Hz, a few lost at start at most
    assert math.isclose(tr.dt, 1 / 30, rel_tol=1e-6)
    plot = spawn("offboard.cli", "plot", str(out), "--out", str(tmp_path / "fig"))
    assert plot.wait(timeout=60) == 0, plot.output()
    assert (tmp_path / "fig" / "errors.png").stat().st_size > 1000
