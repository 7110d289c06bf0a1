"""MAVLink 2 signing key files and the unsigned-message policy, shared by both programs.

Key file: the 32-byte secret, either as 64 hexadecimal characters (whitespace and a
trailing newline allowed; `python -c "import secrets; print(secrets.token_hex(32))" > key`)
or as exactly 32 raw bytes. Keep it private (chmod 600): anyone holding it can command the
vehicle.

Policy (as PX4 and ArduPilot): with a key set, unsigned or wrongly signed frames are refused
except HEARTBEAT and RADIO_STATUS, which radios and ground stations send unsigned.
"""

from __future__ import annotations

import string
from pathlib import Path

from flightspec import SpecError

KEY_BYTES = 32
UNSIGNED_ALLOWED_IDS = frozenset({0, 109})  # HEARTBEAT, RADIO_STATUS


def parse_signing_key(data: bytes, source: str = "<key>") -> bytes:
    """Key file contents -> the 32-byte secret; raises SpecError naming `source`."""
    text = data.strip()
    if len(text) == 2 * KEY_BYTES and all(chr(c) in string.hexdigits for c in text):
        return bytes.fromhex(text.decode("ascii"))
    if len(data) == KEY_BYTES:
        return bytes(data)
    raise SpecError(f"{source}: signing key: expected 64 hex characters or 32 raw bytes, got {len(data)} bytes")


def load_signing_key(path: Path | str) -> bytes:
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise SpecError(f"{path}: signing key: cannot read ({exc.strerror})") from None
    return parse_signing_key(data, str(path))


def allow_unsigned(_mav, msg_id: int) -> bool:
    """pymavlink's allow_unsigned_callback: True for the ids accepted without a signature."""
    return msg_id in UNSIGNED_ALLOWED_IDS
