import json
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from offboard.telemetry import schema
from offboard.telemetry.sink import StepSample

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
vec4 = st.tuples(finite, finite, finite, finite)


def sample(**kw) -> StepSample:
    base = dict(
        vehicle_id="v1",
        seq=7,
        t_s=0.25,
        eta=(1.0, 2.0, 3.0, 0.5),
        nu=(0.1, 0.2, 0.3, 0.4),
        eta_ref=(1.1, 2.1, 3.1, 0.6),
        mu=(0.5, -0.5, 1.0, 0.1),
        d_hat_observer=(0.01, 0.02, 0.03, 0.04),
        d_hat_adaptive=(0.0, 0.0, 0.1, 0.0),
        xi_hat=tuple(range(19)),
        solve_ms=3.5,
        compute_ms=4.0,
        loop_ms=5.0,
        telemetry_age_ms=12.0,
        controller="adaptive_mod",
        status="Solve_Succeeded",
        extra={"note": "x"},
        mu_nmpc=(0.4, -0.5, 1.0, 0.1),
        mu_adaptive=(0.1, 0.0, 0.0, 0.0),
        iterations=6,
        ok=True,
        fallback="none",
        link="offboard",
    )
    base.update(kw)
    return StepSample(**base)


def roundtrip(s: StepSample) -> StepSample:
    wire = {t: json.loads(schema.dumps(p)) for t, p in schema.encode_step(s, 1.7e9).items()}
    return schema.decode_step(wire)


def test_every_controller_topic_is_encoded_and_matches_its_json_schema():
    enc = schema.encode_step(sample(), 1.7e9, {"dropped_queue_full": 3})
    assert tuple(enc) == schema.CONTROLLER_TOPICS
    for topic, payload in enc.items():
        schema.check_payload("controller", topic, payload)
        assert payload["stamp_s"] == 1.7e9 and payload["seq"] == 7
    assert enc["status"]["publisher"] == {"dropped_queue_full": 3}


def test_round_trip_is_exact_for_finite_values():
    s = sample()
    assert roundtrip(s) == s


@given(eta=vec4, mu=vec4, seq=st.integers(0, 2**40))
def test_round_trip_property(eta, mu, seq):
    s = sample(eta=eta, mu=mu, seq=seq)
    assert roundtrip(s) == s


def test_non_finite_values_travel_as_null_and_come_back_nan():
    s = sample(eta=(math.nan, 1.0, math.inf, 0.0), solve_ms=math.nan)
    wire = schema.encode_step(s, 0.0)
    text = schema.dumps(wire["state"]).decode()
    assert "NaN" not in text and "Infinity" not in text  # strict JSON for other languages
    back = roundtrip(s)
    assert math.isnan(back.eta[0]) and math.isnan(back.eta[2]) and math.isnan(back.solve_ms)


def test_decode_rejects_missing_topics_and_bad_payloads():
    wire = schema.encode_step(sample(), 0.0)
    with pytest.raises(schema.SchemaError, match="missing"):
        schema.decode_step({k: v for k, v in wire.items() if k != "timing"})
    wire["state"] = {"vehicle_id": "v1"}
    with pytest.raises(schema.SchemaError):
        schema.decode_step(wire)
    for bad in (b"\xff\x00", b"[1, 2]", b"not json"):
        with pytest.raises(schema.SchemaError):
            schema.loads(bad)


def test_keys_parse_back_and_ids_are_validated():
    k = schema.key("offboard", "v3", "estimate/observer")
    assert schema.parse_key(k) == schema.ParsedKey("offboard", "v3", "estimate/observer")
    assert schema.parse_key("sitl/v3/state") == schema.ParsedKey("sitl", "v3", "state")
    assert schema.parse_key("other/v3/state") is None
    assert schema.parse_key("fleet/a/v3/state", ("fleet/a",)) == schema.ParsedKey("fleet/a", "v3", "state")
    for bad in ("", "a/b", "v*", "v 1", "$x", "a?b"):
        with pytest.raises(schema.SchemaError):
            schema.check_vehicle_id(bad)
    assert schema.default_vehicle_id(3) == "v3"


def test_encoding_schema_names_topic_and_version():
    assert (
        schema.encoding_schema("estimate/adaptive") == f"offboard.telemetry.estimate.adaptive/{schema.SCHEMA_VERSION}"
    )


def test_from_control_step_reads_a_control_step():
    import numpy as np

    from offboard.controllers.nmpc import Fallback
    from offboard.controllers.stack import ControlStep

    step = ControlStep(
        np.ones(4),
        np.ones(4) * 0.9,
        np.ones(4) * 0.1,
        np.zeros(4),
        np.zeros(4),
        np.zeros(0),
        np.arange(4.0),
        True,
        Fallback.SHIFTED,
        "ok",
        4,
        2.0,
        3.0,
    )
    s = StepSample.from_control_step(
        "v2",
        5,
        0.5,
        np.zeros(4),
        np.zeros(4),
        step,
        loop_ms=4.0,
        telemetry_age_ms=10.0,
        controller="mod",
        link="offboard",
    )
    assert s.fallback == "shifted" and s.mu_adaptive == (0.1,) * 4 and s.eta_ref == (0.0, 1.0, 2.0, 3.0)
    assert roundtrip(s) == s
