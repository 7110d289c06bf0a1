"""Who is on the link: the vehicle the session locks onto, which messages count as its own, and
other companions heard.

Trust: the vehicle's sysid/compid come from its first counted HEARTBEAT; from then on only its
messages count. With a signing key, a HEARTBEAT counts only when signed (MAVLink lets unsigned
heartbeats through for radios; a spoofer could otherwise keep a dead link alive or fake a mode),
and a COMMAND_ACK only when it comes from the vehicle's sysid/compid and is addressed to us (or
to everyone). Another onboard controller heard on the link is recorded in `other_companions`.

The address: on UDP every message carries the address its datagram came from. The vehicle's
first counted heartbeat locks its address too (the connection then sends only there); from then
on a message claiming the vehicle's system from any other address is a spoof: ignored, counted
per datagram and source (`spoofed`), logged once per source. On a signed link a validly signed
frame counts from any address (the key, not the address, proves it).

`Peers` decides and counts; it keeps no vehicle state and sends nothing.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

from offboard.link import codec
from offboard.link.autopilot import Autopilot
from offboard.link.codec import Heartbeat
from offboard.link.errors import LinkConflict, VehicleNotFound

_SETPOINT_MESSAGES = ("SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT", "SET_ATTITUDE_TARGET")


@dataclass
class Heard:
    """What arrived on the link, for messages such as "no vehicle heartbeat; heard ..."."""

    by_source: Counter = field(default_factory=Counter)  # (sysid, compid, type) -> count

    def describe(self) -> str:
        if not self.by_source:
            return "nothing"
        parts = [f"{n} x {t} from {s}/{c}" for (s, c, t), n in self.by_source.most_common(6)]
        return ", ".join(parts)


def source(msg) -> tuple[int, int]:
    """(sysid, compid) of a message; frames pymavlink does not know carry them only in their header."""
    src, comp = msg.get_srcSystem(), msg.get_srcComponent()
    data = getattr(msg, "data", None)
    if not src and isinstance(data, (bytes, bytearray)) and len(data) > 6 and data[0] == codec.MAVLINK2_MAGIC:
        src, comp = data[5], data[6]
    return src, comp


class Peers:
    """The trust decisions of one session on `connection` (whose own sysid/compid and key it reads)."""

    def __init__(
        self,
        connection,
        *,
        expected_autopilot: Autopilot | None = None,
        target_system: int | None = None,
        log: Callable[[str], None],
    ):
        self.connection = connection
        self.log = log
        self.expected_autopilot = expected_autopilot
        self.target_system = target_system
        self.target_component: int | None = None
        self.vehicle_address = None  # UDP: where the vehicle's first counted heartbeat came from
        self.heard = Heard()
        self.other_companions: dict[tuple[int, int], str] = {}  # (sysid, compid) -> what gave it away
        self.ignored_unsigned_heartbeats = 0
        self.ignored_acks = 0
        self.spoofed: Counter = Counter()  # source address -> datagrams claiming the vehicle's system
        self._last_spoofed: dict = {}  # source address -> number of its last datagram counted

    @property
    def signed_link(self) -> bool:
        return getattr(self.connection, "signing_key", None) is not None

    def note(self, msg, kind: str, src: int, comp: int) -> None:
        """Count every message heard; one not from us may give another companion away."""
        self.heard.by_source[(src, comp, kind)] += 1
        if (src, comp) != (getattr(self.connection, "source_system", None), self.connection.source_component):
            self._watch_for_companion(msg, kind, src, comp)

    def _watch_for_companion(self, msg, kind: str, src: int, comp: int) -> None:
        """Another onboard controller on the link: its heartbeat, or setpoints it streams (forwarded)."""
        if (src, comp) in self.other_companions:
            return
        why = None
        if kind == "HEARTBEAT" and msg.type == codec.MAV_TYPE_ONBOARD_CONTROLLER:
            why = "HEARTBEAT as an onboard controller"
        elif kind in _SETPOINT_MESSAGES:
            why = f"streaming {kind}"
        if why is not None:
            self.other_companions[(src, comp)] = why
            self.log(f"warning: another companion on the link: {src}/{comp} ({why})")

    def heartbeat_counts(self, hb: Heartbeat, signed: bool) -> bool:
        """Whether a HEARTBEAT is the vehicle's: a vehicle, the locked (or asked-for) sysid/compid and
        autopilot, and signed on a signed link."""
        if not hb.is_vehicle:
            return False
        if self.target_component is None and hb.compid != codec.MAV_COMP_ID_AUTOPILOT1:
            return False  # the vehicle is its autopilot, component 1
        if self.target_system is not None and hb.sysid != self.target_system:
            return False
        if self.target_component is not None and hb.compid != self.target_component:
            return False
        autopilot = Autopilot.from_heartbeat(hb)
        if autopilot is None or (self.expected_autopilot is not None and autopilot is not self.expected_autopilot):
            return False
        if self.signed_link and not signed:
            # MAVLink passes unsigned heartbeats (radios send them); on a signed link they prove nothing
            self.ignored_unsigned_heartbeats += 1
            if self.ignored_unsigned_heartbeats == 1:
                self.log(f"warning: ignoring unsigned HEARTBEAT from {hb.sysid}/{hb.compid} on a signed link")
            return False
        return True

    def lock(self, hb: Heartbeat, address) -> None:
        """The vehicle's first counted heartbeat: from now on only its sysid/compid count."""
        self.target_system, self.target_component = hb.sysid, hb.compid
        self.vehicle_address = address
        lock_peer = getattr(self.connection, "lock_peer", None)
        if address is not None and lock_peer is not None:
            lock_peer(address)

    def address_ok(self, msg, src: int) -> bool:
        """False for a message claiming the vehicle's system from another address than the vehicle's
        (unless validly signed on a signed link); such datagrams are counted in `spoofed`."""
        address = getattr(msg, "_peer_address", None)
        if self.vehicle_address is None or address is None or address == self.vehicle_address:
            return True
        if src != self.target_system or (self.signed_link and getattr(msg, "_signed", False)):
            return True
        datagram = getattr(msg, "_datagram", None)
        if datagram is None or self._last_spoofed.get(address) != datagram:
            self._last_spoofed[address] = datagram
            self.spoofed[address] += 1
            if self.spoofed[address] == 1:
                self.log(
                    f"warning: ignoring datagrams from {address[0]}:{address[1]} claiming system {src} "
                    f"(the vehicle is at {self.vehicle_address[0]}:{self.vehicle_address[1]})"
                )
        return False

    def spoofed_summary(self) -> list[str]:
        """One line per source: spoofed: N datagrams from HOST:PORT claiming system S."""
        return [
            f"spoofed: {n} datagrams from {a[0]}:{a[1]} claiming system {self.target_system}"
            for a, n in self.spoofed.most_common()
        ]

    def from_vehicle(self, sysid: int, comp: int) -> bool:
        """A message from the vehicle's autopilot (not another of its components, such as a camera or gimbal)."""
        if self.target_system is None or sysid != self.target_system:
            return False
        return self.target_component is None or comp in (self.target_component, 0)

    def ack_is_ours(self, msg, comp: int) -> bool:
        """A COMMAND_ACK from the autopilot, addressed to us or to everyone; the others are counted."""
        to_system = getattr(msg, "target_system", 0)
        to_component = getattr(msg, "target_component", 0)
        ours = (
            comp == self.target_component
            and to_system in (0, getattr(self.connection, "source_system", to_system))
            and to_component in (0, self.connection.source_component)
        )
        if not ours:
            self.ignored_acks += 1
        return ours

    def not_found(self, timeout_s: float, url: str) -> VehicleNotFound:
        """The error for no counted vehicle heartbeat within `timeout_s`: what was heard instead."""
        want = f" {self.expected_autopilot.value}" if self.expected_autopilot else ""
        stats = getattr(self.connection, "stats", None)
        garbage = f"; {stats.garbage} garbage frames" if stats and stats.garbage else ""
        unsigned = (
            f"; {self.ignored_unsigned_heartbeats} unsigned vehicle heartbeats ignored (signing key "
            "given here: is the same key set on the vehicle?)"
            if self.ignored_unsigned_heartbeats
            else ""
        )
        return VehicleNotFound(
            f"no{want} {'signed ' if self.signed_link else ''}vehicle HEARTBEAT on {url} within "
            f"{timeout_s:g} s; heard: {self.heard.describe()}{garbage}{unsigned}"
        )

    def conflict(self, url: str) -> LinkConflict:
        """The error for other companions heard on the link."""
        who = ", ".join(f"{s}/{c} ({why})" for (s, c), why in self.other_companions.items())
        return LinkConflict(
            f"another companion is already on vehicle {self.target_system} via {url}: "
            f"{who}; refusing to command it (stop the other one first)"
        )
