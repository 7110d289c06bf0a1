"""link set-up: lock keys per URL form, the lock between processes, the round trip joining the dead time."""

import subprocess
import sys

import pytest

from flightspec.autopilot import ResponseSpec
from offboard.link.session import LinkConflict
from offboard.link.setup import LinkLock, netns_tag, url_lock_key, vehicle_lock_key, with_link_delay


def test_lock_keys_name_the_shared_resource():
    ns = netns_tag()
    assert url_lock_key("udpin:0.0.0.0:14543") == f"{ns}udp-listen-any-14543"
    assert url_lock_key("udpin:127.0.0.1:14543") == f"{ns}udp-listen-127.0.0.1-14543"
    # udpout to the vehicle and the vehicle heard on a udpin link are the same vehicle
    assert url_lock_key("udpout:localhost:14583") == vehicle_lock_key(("127.0.0.1", 14583))
    assert url_lock_key("tcp:127.0.0.1:5760") == f"{ns}tcp-vehicle-127.0.0.1-5760"
    assert url_lock_key("serial:/dev/ttyACM0:921600").startswith("serial-_dev_ttyACM0")
    assert vehicle_lock_key(None) is None


def test_second_process_is_refused_and_lock_freed_when_holder_dies(tmp_path):
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            (
                "import sys, time; from pathlib import Path; from offboard.link.setup import LinkLock; "
                f"lock = LinkLock(Path({str(tmp_path)!r})); lock.claim('udp-listen-1'); "
                "print('held', flush=True); time.sleep(30)"
            ),
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(LinkConflict, match=rf"udp-listen-1.*pid {holder.pid}"):
            LinkLock(tmp_path).claim("udp-listen-1")
    finally:
        holder.kill()
        holder.wait()
    lock = LinkLock(tmp_path)
    lock.claim("udp-listen-1")  # the OS released it with the process
    assert lock.keys == ["udp-listen-1"]
    lock.release()


def test_round_trip_joins_the_dead_time_only_when_it_matters():
    response = ResponseSpec(dead_time_s=(0.2, 0.2, 0.05, 0.06), accel_max=(2.5, 2.5, 2.5, 3.0))
    out = with_link_delay(response, 0.3, 1 / 30)
    assert out.dead_time_s == pytest.approx((0.5, 0.5, 0.35, 0.36)) and out.accel_max == response.accel_max
    assert with_link_delay(response, 0.01, 1 / 30) is None  # under half a period: no step of prediction
    assert with_link_delay(response, None, 1 / 30) is None  # no TIMESYNC answer


class _Heartbeat:
    sysid, compid = 1, 1


class _FakeSession:
    """Enough of VehicleSession for establish(): a disarmed ArduCopter that streams nothing yet."""

    url, signed_link, vehicle_address, mode, armed = "tcp:127.0.0.1:5760", False, None, "STABILIZE", False

    def __init__(self):
        self.autopilot = type("Ap", (), {"value": "ardupilot", "tracking_mode": "GUIDED"})()
        self.streams_requested = False

    def wait_for_vehicle(self, timeout_s):
        return _Heartbeat()

    def listen_for_companions(self, seconds):
        pass

    def start_streams(self, rates, timeout_s):
        self.streams_requested = True
        raise AssertionError("a refusal decided on the heartbeat must not wait for the streams")


def test_a_refusal_on_the_heartbeat_comes_before_any_stream_is_requested(tmp_path):
    from offboard.flight.safety import SafetyMonitor
    from offboard.link.setup import Refused, establish

    ses = _FakeSession()
    refuse = lambda s: SafetyMonitor.engage_refusal(s.armed, s.mode, s.autopilot.tracking_mode, False, False)  # noqa: E731
    with pytest.raises(Refused, match="--arm was not given"):
        establish(ses, LinkLock(tmp_path), connect_timeout_s=1.0, stream_rate_hz=50.0, refuse=refuse)
    assert not ses.streams_requested
