"""Setting up the link before anything is commanded: one companion per vehicle, the vehicle found,
its telemetry streams requested and verified, the round trip measured.

    lock = LinkLock()                 # no I/O
    lock.claim_url(url)               # before the socket is opened: a second listener would steal
                                      # the first one's telemetry (UDP port reuse)
    session.open()
    report = establish(session, lock, connect_timeout_s=15, stream_rate_hz=50)
    ...
    lock.release()

Every failure raises a LinkSetupError (VehicleNotFound, LinkConflict, StreamError) whose message
says what was heard and what to do; the vehicle has then been sent nothing but our heartbeat,
stream requests and TIMESYNC.
"""

from __future__ import annotations

import fcntl
import os
import re
import socket
import tempfile
from dataclasses import dataclass, field, replace
from pathlib import Path

from flightspec.autopilot import ResponseSpec
from offboard.link import codec, health
from offboard.link.connection import parse_url
from offboard.link.session import LinkConflict, VehicleSession

LOCK_DIR_ENV = "OFFBOARD_LOCK_DIR"


def lock_dir() -> Path:
    """Where the per-link lock files live: $OFFBOARD_LOCK_DIR, else a per-user folder in the temp dir."""
    explicit = os.environ.get(LOCK_DIR_ENV)
    return Path(explicit) if explicit else Path(tempfile.gettempdir()) / f"offboard-locks-{os.getuid()}"


def _host(host: str) -> str:
    try:
        return socket.gethostbyname(host)
    except OSError:
        return host


def netns_tag() -> str:
    """The network namespace this process is in (`net<inode of /proc/self/ns/net>-`), '' where unknown.
    Ports and loopback addresses are per namespace: two flights in separate `unshare -n` namespaces
    use different sockets even with the same URL, so their locks must differ too."""
    try:
        return f"net{os.stat('/proc/self/ns/net').st_ino}-"
    except OSError:
        return ""


def _any_host(host: str) -> bool:
    return host in ("", "0.0.0.0", "::", "*")


def url_lock_key(url: str) -> str:
    """The resource a link URL holds, in this network namespace: a local UDP address, a remote
    vehicle address, a device. A listener on every address (`udpin:0.0.0.0:P`) is keyed `any`."""
    kind, _, rest = url.partition(":")
    if kind == "udpin":
        host, _, port = rest.rpartition(":")
        return f"{netns_tag()}udp-listen-{'any' if _any_host(host) else _host(host)}-{port}"
    if kind in ("udpout", "tcp"):
        host, _, port = rest.rpartition(":")
        return f"{netns_tag()}{'udp' if kind == 'udpout' else 'tcp'}-vehicle-{_host(host)}-{port}"
    device, _baud = parse_url(url)
    return "serial-" + re.sub(r"[^A-Za-z0-9._-]", "_", os.path.realpath(device))


def url_shared_keys(url: str) -> list[str]:
    """Keys a link shares with links that do not overlap it: a listener on one address shares the
    port's `any` key with listeners on other addresses, and a listener on every address takes that
    key alone (it would hear their datagrams)."""
    kind, _, rest = url.partition(":")
    if kind != "udpin":
        return []
    host, _, port = rest.rpartition(":")
    return [] if _any_host(host) else [f"{netns_tag()}udp-listen-any-{port}"]


def vehicle_lock_key(address) -> str | None:
    """The vehicle's own UDP address (where its datagrams come from), whatever URL form reached it."""
    if not address:
        return None
    host, port = address[0], address[1]
    return f"{netns_tag()}udp-vehicle-{_host(host)}-{port}"


class LinkLock:
    """Advisory locks (flock) on per-link files: held for the process's life, released by the OS if it
    dies. A second `offboard run` on the same link endpoint or vehicle, in the same network
    namespace, finds them taken and is refused."""

    def __init__(self, directory: Path | None = None):
        self.directory = directory
        self._held: dict[str, int] = {}
        self._shared: set[str] = set()

    def claim(self, key: str, *, shared: bool = False) -> None:
        if key in self._held:
            return
        folder = self.directory or lock_dir()
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / f"{key}.lock"
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o600)
        try:
            fcntl.flock(fd, (fcntl.LOCK_SH if shared else fcntl.LOCK_EX) | fcntl.LOCK_NB)
        except OSError:
            holder = os.pread(fd, 200, 0).decode("utf-8", "replace").strip() or "another process"
            os.close(fd)
            raise LinkConflict(
                f"another companion holds this link ({key}): {holder}; refusing to start (lock {path})"
            ) from None
        if shared:
            self._shared.add(key)
        else:
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"offboard run, pid {os.getpid()}\n".encode(), 0)
        self._held[key] = fd

    def claim_url(self, url: str) -> None:
        self.claim(url_lock_key(url))
        for key in url_shared_keys(url):
            self.claim(key, shared=True)

    def release(self) -> None:
        for key, fd in self._held.items():
            try:
                if key not in self._shared:
                    os.ftruncate(fd, 0)
            finally:
                os.close(fd)
        self._held.clear()
        self._shared.clear()

    @property
    def keys(self) -> list[str]:
        return sorted(self._held)


@dataclass
class LinkReport:
    """What establish() found, for the log and results.json."""

    vehicle: str = ""
    autopilot: str = ""
    streams: dict = field(default_factory=dict)  # name -> {requested_hz, measured_hz, how, ok}
    rtt_ms: float | None = None  # median TIMESYNC round trip before the flight
    signed: bool = False
    locks: list = field(default_factory=list)

    def as_dict(self) -> dict:
        return {
            "vehicle": self.vehicle,
            "autopilot": self.autopilot,
            "streams": self.streams,
            "rtt_ms_preflight": self.rtt_ms,
            "signed": self.signed,
            "locks": self.locks,
        }


class Refused(Exception):
    """The vehicle's heartbeat alone decides that the companion must not fly it (exit 6)."""


def establish(
    session: VehicleSession,
    lock: LinkLock,
    *,
    connect_timeout_s: float,
    stream_rate_hz: float,
    listen_s: float = 1.2,
    stream_timeout_s: float = 60.0,
    health_rate_hz: float = health.HEALTH_RATE_HZ,
    log=lambda text: None,
    refuse=None,
) -> LinkReport:
    """Find the vehicle, make sure no other companion is on it, get its streams, measure the round trip.

    `refuse(session) -> reason | None` is asked once the heartbeat is known, before any stream is
    requested: a refusal that needs only the heartbeat (disarmed without --arm, someone else's
    vehicle) comes at once, not after the autopilot's position stream (ArduPilot: 20-40 s after
    boot, once its EKF has an origin), and raises Refused."""
    hb = session.wait_for_vehicle(connect_timeout_s)
    key = vehicle_lock_key(session.vehicle_address)
    if key is not None:
        lock.claim(key)
    session.listen_for_companions(listen_s)
    log(
        f"vehicle {hb.sysid}/{hb.compid} ({session.autopilot.value}, mode {session.mode}) on {session.url}"
        + (", signed link" if session.signed_link else "")
    )
    reason = refuse(session) if refuse is not None else None
    if reason:
        raise Refused(reason)
    checks = session.start_streams(
        {codec.MSG_ID_LOCAL_POSITION_NED: stream_rate_hz, codec.MSG_ID_ATTITUDE: stream_rate_hz},
        timeout_s=stream_timeout_s,
    )
    report = LinkReport(
        vehicle=f"{hb.sysid}/{hb.compid}",
        autopilot=session.autopilot.value,
        signed=session.signed_link,
        locks=lock.keys,
    )
    for c in checks.values():
        report.streams[c.name] = {
            "requested_hz": c.requested_hz,
            "measured_hz": round(c.measured_hz, 1),
            "how": c.how,
            "ok": c.ok,
        }
        note = "" if c.ok else " - slower than half the rate asked for"
        log(f"stream {c.name}: {c.measured_hz:.1f} Hz ({c.how}){note}")
    for msg_id in health.HEALTH_STREAMS.get(session.autopilot, ()):  # optional: flown without them (warned)
        session.request_message_interval(msg_id, health_rate_hz)
    rtt = session.measure_round_trip()
    report.rtt_ms = None if rtt is None else round(rtt * 1e3, 2)
    log("link round trip (TIMESYNC): " + ("no answer" if rtt is None else f"{rtt * 1e3:.1f} ms"))
    return report


def with_link_delay(response: ResponseSpec, rtt_s: float | None, period_s: float) -> ResponseSpec | None:
    """The autopilot's response with the link's round trip added to every axis' dead time (a command
    travels one way, the telemetry it acts on came the other), or None when the round trip is below
    half a control period (it would not change the prediction by a step)."""
    if rtt_s is None or rtt_s < 0.5 * period_s:
        return None
    return replace(response, dead_time_s=tuple(d + rtt_s for d in response.dead_time_s))


def link_summary(report: LinkReport, session: VehicleSession) -> dict:
    """results.json's "link": the set-up report plus the round trips measured in flight (ms, loop clock)."""
    rtts = sorted(session.rtt_samples_s)
    out = report.as_dict()
    if rtts:
        pick = lambda q: round(rtts[min(len(rtts) - 1, int(q * len(rtts)))] * 1e3, 2)  # noqa: E731
        # answers are read once per control period, so these include up to one period of waiting
        out["rtt_ms_in_flight"] = {
            "median": pick(0.5),
            "p95": pick(0.95),
            "max": round(rtts[-1] * 1e3, 2),
            "samples": len(rtts),
        }
    out["ignored_unsigned_heartbeats"] = session.ignored_unsigned_heartbeats
    out["ignored_acks"] = session.ignored_acks
    out["other_companions"] = [f"{s}/{c}: {why}" for (s, c), why in session.other_companions.items()]
    out["spoofed_datagrams"] = {f"{a[0]}:{a[1]}": n for a, n in session.peers.spoofed.items()}
    stats = getattr(session.connection, "stats", None)
    if stats is not None:
        out["garbage"], out["kernel_drops"], out["rcvbuf_bytes"] = stats.garbage, stats.kernel_drops, stats.rcvbuf_bytes
    return out
