"""sitl_plant/telemetry.py and offboard/telemetry/schema.py describe the same truth topics."""

import json

from offboard.telemetry import schema
from sitl_plant import telemetry as plant_tel


def test_plant_payloads_follow_the_offboard_truth_schema():
    payloads = plant_tel.truth_payloads(
        "v2", 3, 1.5, 1.7e9, (1, 2, 3, 0.1), (0.1, 0, 0, 0.2), (0.5, float("nan"), 0, 0), 0.75, "OFFBOARD", True
    )
    assert set(payloads) == set(schema.TRUTH_TOPICS)
    for topic, payload in payloads.items():
        wire = json.loads(json.dumps(payload, allow_nan=False))
        schema.check_payload("truth", topic, wire)
        assert set(wire) == set(schema.json_schema("truth", topic)["properties"])  # no extra or missing field
    assert payloads["disturbance"]["d"][1] is None  # non-finite -> null, as on the controller side


def test_defaults_and_prefix_agree():
    assert plant_tel.PREFIX == schema.TRUTH_PREFIX
    assert plant_tel.SCHEMA_VERSION == schema.SCHEMA_VERSION
    for i in (0, 7, 123):
        assert plant_tel.default_vehicle_id(i) == schema.default_vehicle_id(i)
    for vid in ("v1", "uav-2.a", "bad/id", "x*"):
        assert plant_tel.valid_vehicle_id(vid) == _ok(vid)


def _ok(vid):
    try:
        schema.check_vehicle_id(vid)
        return True
    except schema.SchemaError:
        return False
