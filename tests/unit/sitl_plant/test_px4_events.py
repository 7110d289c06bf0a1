"""The persona's PX4 events mean to the companion what the plant says (two tables, one meaning)."""

import pytest

from offboard.link.px4_events import event_text
from sitl_plant import messages as plant_messages

CASES = [
    ("Arming denied: no offboard signal", "Arming denied: Resolve system health failures first"),
    ("Armed", "Armed by external command"),
    ("Disarmed by landing", "Disarmed by landing"),
    ("Disarmed (forced)", "Disarmed by external command"),
    ("Failsafe: offboard lost, returning", "Failsafe activated: switching to RTL"),
    ("Failsafe: offboard lost, landing", "Failsafe activated: switching to Land"),
    ("Failsafe: offboard lost, holding position", "Failsafe activated: switching to Hold"),
    ("Landing detected", "Landing detected"),
]


@pytest.mark.parametrize("said,shown", CASES)
def test_event_ids_decode_to_the_plants_meaning(said, shown):
    from tests.unit.sitl_plant.test_loop import _loop

    loop, link, _ = _loop()
    loop.outbox.event(6, said)
    ev = [m for m in link.out if m.get_type() == "EVENT"][-1]
    assert ev.get_msgId() == 410 and ev.id >> 24 == plant_messages.PX4_NAMESPACE
    assert event_text(ev.id, bytes(ev.arguments)) == shown
