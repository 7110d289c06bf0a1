"""What the simulated vehicle sends unasked: each link's streams, and its announcements.

Every link has its own RateScheduler: an onboard link starts with the persona's streams (PX4:
ONBOARD_RATES_HZ; ArduPilot: HEARTBEAT only, until asked), a GCS link with GCS_RATES_HZ, which
includes the ground-truth bundle (TRUTH_ID). Announcements follow the persona: ArduPilot sends a
HEARTBEAT at once on a mode or arming change and its events as STATUSTEXT; PX4 shows a change in
its next periodic HEARTBEAT / CURRENT_MODE and reports events as EVENT messages.
"""

from __future__ import annotations

from sitl_plant.endpoint import Link, mavlink
from sitl_plant.messages import CURRENT_MODE_ID, EVENT_SEQUENCE_ID, MessageBuilder
from sitl_plant.streams import RateScheduler

M = mavlink
TRUTH_ID = -1  # pseudo message id of the ground-truth bundle (GCS link)
# The onboard-link streams of PX4 (as a real PX4 SIH streams them, docs/sitl_plant.md; those the plant
# has something to say in). ArduPilot streams only HEARTBEAT until asked (SET_MESSAGE_INTERVAL,
# REQUEST_DATA_STREAM); any of these rates is then its default.
ONBOARD_RATES_HZ = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0,
    M.MAVLINK_MSG_ID_ODOMETRY: 30.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 100.0,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 50.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 50.0,
    M.MAVLINK_MSG_ID_ALTITUDE: 10.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 5.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
    M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
    M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 10.0,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
    M.MAVLINK_MSG_ID_VFR_HUD: 10.0,
    M.MAVLINK_MSG_ID_TIMESYNC: 10.0,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: 7.5,  # measured on PX4 SIH's onboard link
    M.MAVLINK_MSG_ID_ESTIMATOR_STATUS: 1.0,
    CURRENT_MODE_ID: 0.5,
    EVENT_SEQUENCE_ID: 1.0 / 3.0,
}
PX4_ONLY = (CURRENT_MODE_ID, EVENT_SEQUENCE_ID, M.MAVLINK_MSG_ID_ESTIMATOR_STATUS)
ARDUPILOT_ONLY = (M.MAVLINK_MSG_ID_EKF_STATUS_REPORT,)
# sent only when asked for (SET_MESSAGE_INTERVAL, REQUEST_DATA_STREAM's EXTRA3): ArduPilot's EKF report
ON_REQUEST = (M.MAVLINK_MSG_ID_EKF_STATUS_REPORT,)
GCS_RATES_HZ = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 5.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 10.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
    TRUTH_ID: 10.0,
}


class Outbox:
    """The links' streams and the vehicle's announcements.

    `vehicle` (sitl_plant.modes.Vehicle) queues its changes and events; `clock` stamps the PX4 events."""

    def __init__(self, onboard_links: list[Link], gcs_links: list[Link], messages: MessageBuilder, vehicle, clock):
        self.onboard_links = onboard_links
        self.gcs_links = gcs_links
        self.messages = messages
        self.vehicle = vehicle
        self.clock = clock
        self.px4 = vehicle.px4
        self.schedulers: dict[int, RateScheduler] = {}  # by id(link)
        onboard = {k: v for k, v in ONBOARD_RATES_HZ.items()} if self.px4 else {M.MAVLINK_MSG_ID_HEARTBEAT: 1.0}
        for link in onboard_links:
            self.schedulers[id(link)] = RateScheduler(onboard)
        for link in gcs_links:
            self.schedulers[id(link)] = RateScheduler(GCS_RATES_HZ)

    @property
    def links(self) -> list[Link]:
        return self.onboard_links + self.gcs_links

    def send_due(self, now: float) -> None:
        """Every stream whose time has come, on every link."""
        for link in self.links:
            sched = self.schedulers[id(link)]
            for msg_id in sched.due(now):
                self.send_stream(link, msg_id, now)

    def send_stream(self, link: Link, msg_id: int, now: float) -> None:
        if msg_id == TRUTH_ID:
            for msg in self.messages.truth_messages(now):
                link.send(msg)
            return
        msg = self.messages.build(msg_id, now)
        if msg is not None:
            link.send(msg)

    def announce(self) -> None:
        """ArduPilot: a mode or arming change is announced by a HEARTBEAT at once, events by STATUSTEXT.

        PX4: the change shows in the next 1 Hz HEARTBEAT and 0.5 Hz CURRENT_MODE only, and
        refusals/failsafes are EVENT messages (the text goes to the plant's console)."""
        veh = self.vehicle
        if veh.changed:
            veh.changed = False
            if not self.px4:
                for link in self.links:
                    link.send(self.messages.heartbeat())
        while veh.events:
            sev, text = veh.events.pop(0)
            if self.px4:
                self.event(sev, text)
            else:
                self.statustext(sev, text)

    def event(self, severity: int, text: str) -> None:
        """A PX4 EVENT to every link (no text on the wire, as PX4: the text is printed)."""
        msg = self.messages.event(severity, text, self.clock.now())
        for link in self.links:
            link.send(msg)
        print(f"sitl-plant event {self.messages.event_seq}: {text}", flush=True)

    def statustext(self, severity: int, text: str) -> None:
        for link in self.links:
            link.send(M.MAVLink_statustext_message(severity, text.encode()[:50]))
