"""GUID_TIMEOUT lowered for a flight and restored, with the original kept across a companion's kill."""

from __future__ import annotations

import json

from offboard.link.params import GuidedTimeout, read_param, set_param


class _Clock:
    def __init__(self):
        self.t = 0.0

    def now(self) -> float:
        return self.t

    def sleep_until(self, t: float) -> None:
        self.t = max(self.t, t)


class _Msg:
    def __init__(self, name: str, value: float):
        self.param_id, self.param_value = name.encode(), value


class _Vehicle:
    """Answers PARAM_REQUEST_READ and PARAM_SET as ArduPilot does (PARAM_VALUE), unless mute."""

    def __init__(self, session, params: dict, mute: bool = False):
        self.session, self.params, self.mute = session, params, mute

    def send(self, msg) -> None:
        name = msg.param_id.decode() if isinstance(msg.param_id, bytes) else msg.param_id
        if msg.get_type() == "PARAM_SET":
            self.params[name] = msg.param_value
        if not self.mute:
            self.session.param_values.append(_Msg(name, self.params[name]))


class _Session:
    def __init__(self, params: dict, mute: bool = False):
        self.clock = _Clock()
        self.param_values: list = []
        self.connection = _Vehicle(self, params, mute)
        self.outbox = type("Outbox", (), {"target": staticmethod(lambda: (1, 1))})()

    def update(self) -> None:
        pass


def test_read_and_set_confirm_the_echo():
    ses = _Session({"GUID_TIMEOUT": 3.0})
    assert read_param(ses, "GUID_TIMEOUT") == 3.0
    assert set_param(ses, "GUID_TIMEOUT", 1.0) == 1.0 and ses.connection.params["GUID_TIMEOUT"] == 1.0
    assert read_param(_Session({"GUID_TIMEOUT": 3.0}, mute=True), "GUID_TIMEOUT", timeout_s=0.1) is None


def test_lowered_then_restored_and_the_state_file_goes(tmp_path):
    ses, state = _Session({"GUID_TIMEOUT": 3.0}), tmp_path / "v.json"
    g = GuidedTimeout(ses, 1.0, state, log=lambda text: None)
    assert g.lower() and ses.connection.params["GUID_TIMEOUT"] == 1.0
    assert json.loads(state.read_text())["original_s"] == 3.0  # written before the PARAM_SET
    g.restore()
    assert ses.connection.params["GUID_TIMEOUT"] == 3.0 and not state.exists()
    assert g.report == {"param": "GUID_TIMEOUT", "wanted_s": 1.0, "original_s": 3.0, "found_s": 3.0, "set_s": 1.0,
                        "restored_s": 3.0}  # fmt: skip


def test_after_a_kill_the_next_run_restores_the_recorded_original(tmp_path):
    params, state, lines = {"GUID_TIMEOUT": 2.5}, tmp_path / "v.json", []
    GuidedTimeout(_Session(params), 1.0, state, log=lines.append).lower()  # ... and then SIGKILL
    assert params["GUID_TIMEOUT"] == 1.0 and state.exists()
    g = GuidedTimeout(_Session(params), 1.0, state, log=lines.append)
    assert g.lower() and g.original_s == 2.5  # not the 1 s it found
    assert "left lowered by a companion that did not finish" in lines[-2]
    g.restore()
    assert params["GUID_TIMEOUT"] == 2.5 and not state.exists()


def test_a_value_changed_since_the_kill_is_the_users(tmp_path):
    params, state = {"GUID_TIMEOUT": 3.0}, tmp_path / "v.json"
    GuidedTimeout(_Session(params), 1.0, state, log=lambda text: None).lower()
    params["GUID_TIMEOUT"] = 4.0  # the user set it meanwhile: the stale record is not applied
    g = GuidedTimeout(_Session(params), 1.0, state, log=lambda text: None)
    g.lower()
    g.restore()
    assert params["GUID_TIMEOUT"] == 4.0


def test_a_stricter_value_is_left_alone_and_a_mute_vehicle_is_said(tmp_path):
    params = {"GUID_TIMEOUT": 0.5}
    g = GuidedTimeout(_Session(params), 1.0, tmp_path / "v.json", log=lambda text: None)
    assert g.lower() and params["GUID_TIMEOUT"] == 0.5 and not (tmp_path / "v.json").exists()
    g.restore()
    assert params["GUID_TIMEOUT"] == 0.5
    lines = []
    mute = GuidedTimeout(_Session({"GUID_TIMEOUT": 3.0}, mute=True), 1.0, tmp_path / "m.json", log=lines.append)
    mute.timeout_s = 0.1
    assert not mute.lower() and "no PARAM_VALUE answer" in lines[-1] and "error" in mute.report
