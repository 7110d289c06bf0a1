"""Signing key files: hex or raw, anything else a SpecError naming the file."""

import pytest

from flightspec import SpecError
from flightspec.signing import UNSIGNED_ALLOWED_IDS, allow_unsigned, load_signing_key, parse_signing_key


def test_hex_and_raw_forms(tmp_path):
    raw = bytes(range(32))
    (tmp_path / "hex").write_text(raw.hex().upper() + "\n")
    (tmp_path / "raw").write_bytes(raw)
    assert load_signing_key(tmp_path / "hex") == raw
    assert load_signing_key(tmp_path / "raw") == raw


@pytest.mark.parametrize("data", [b"", b"abc", b"0" * 63, b"g" * 64, bytes(33)])
def test_bad_keys_raise(data):
    with pytest.raises(SpecError, match="signing key"):
        parse_signing_key(data, "k")


def test_missing_file_names_it(tmp_path):
    with pytest.raises(SpecError, match="nope"):
        load_signing_key(tmp_path / "nope")


def test_policy_is_heartbeat_and_radio_status_only():
    assert UNSIGNED_ALLOWED_IDS == {0, 109}
    assert allow_unsigned(None, 0) and allow_unsigned(None, 109)
    assert not allow_unsigned(None, 76) and not allow_unsigned(None, 84)  # COMMAND_LONG, SET_POSITION_TARGET
