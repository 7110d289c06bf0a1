"""The live outputs' bad cases: a Foxglove port already taken, bad flags, a ROS-invalid id."""

import argparse
import logging
import socket

import pytest

from flightspec import SpecError, load_scenario
from offboard.telemetry.foxglove_sink import FoxgloveSink
from offboard.telemetry.live import LiveOutputs, TeeSink, add_live_args
from tests.conftest import CONFIG
from tests.unit.telemetry.test_schema import sample

HOVER = load_scenario(CONFIG / "scenarios" / "hover.toml")


def args(*argv):
    p = argparse.ArgumentParser()
    add_live_args(p)
    ns = p.parse_args(list(argv))
    ns.vehicle_id = "v3"
    return ns


def test_foxglove_port_in_use_warns_once_counts_and_never_raises(caplog):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with caplog.at_level(logging.WARNING, logger="offboard.telemetry.foxglove_sink"):
            sink = FoxgloveSink("v3", port).open()
            for seq in range(5):
                sink.publish(sample(seq=seq))
            sink.close()
    assert sink.unavailable and sink.publish_failed == 5 and sink.published == 0
    assert "foxglove unavailable" in sink.summary()
    assert len([r for r in caplog.records if "foxglove off" in r.getMessage()]) == 1


def test_flags_parse_and_bad_values_are_spec_errors():
    a = args("--foxglove")
    assert a.foxglove == 8765 and not a.ros2 and a.foxglove_host == "127.0.0.1"
    assert args("--foxglove", "9000", "--ros2").foxglove == 9000
    with pytest.raises(SpecError, match="--ros-domain-id: must be 0-232"):
        LiveOutputs.open(args("--ros2", "--ros-domain-id", "300"), HOVER, 1.0, 30.0, log=lambda _t: None)
    with pytest.raises(SpecError, match="must be 0-65535"):
        LiveOutputs.open(args("--foxglove", "70000"), HOVER, 1.0, 30.0, log=lambda _t: None)
    bad = args("--ros2")
    bad.vehicle_id = "v.3"  # a fine zenoh chunk, not a ROS name token
    with pytest.raises(SpecError, match="ROS 2 namespace"):
        LiveOutputs.open(bad, HOVER, 1.0, 30.0, log=lambda _t: None)


def test_no_flags_no_outputs_and_the_tee_reaches_every_sink():
    live = LiveOutputs.open(args(), HOVER, 1.0, 30.0, log=lambda _t: None)
    primary = object()
    assert live.sinks == [] and live.tee(primary) is primary

    class Sink:
        def __init__(self):
            self.got, self.closed = [], False

        def publish(self, s):
            self.got.append(s.seq)

        def close(self):
            self.closed = True

    a, b = Sink(), Sink()
    tee = TeeSink([a, b])
    tee.publish(sample(seq=4))
    tee.close()
    assert a.got == b.got == [4] and a.closed and b.closed
