"""Opening a Zenoh session from command-line arguments, the same way in every command.

Defaults (no flags): peer mode on loopback, multicast scouting off, explicit endpoints.
With no endpoint given, the first process on the machine listens on the local rendezvous
`tcp/127.0.0.1:7447` (port from $OFFBOARD_ZENOH_RENDEZVOUS_PORT if set); later ones listen on an
ephemeral loopback port and connect to it.
Zenoh's gossip then tells every peer the others' locators, so they mesh directly and keep
talking when the first process exits (peers re-dial their connect endpoints).

    --zenoh-connect EP    dial EP (repeatable), e.g. tcp/192.168.1.10:7447 (a router)
    --zenoh-listen EP     listen on EP (repeatable), e.g. tcp/127.0.0.1:0
    --zenoh-mode MODE     peer (default) or client (needs a router)
    --zenoh-config FILE   a Zenoh JSON5 configuration, used as is; the flags above override it
"""

from __future__ import annotations

import argparse
import json
import logging
import os
from dataclasses import dataclass, field
from pathlib import Path

from offboard.ports import port_free

LOCAL_RENDEZVOUS_PORT = 7447
LOCAL_RENDEZVOUS = f"tcp/127.0.0.1:{LOCAL_RENDEZVOUS_PORT}"
RENDEZVOUS_ENV = "OFFBOARD_ZENOH_RENDEZVOUS_PORT"  # moves the local rendezvous (tests, a second fleet)
EPHEMERAL_LOOPBACK = "tcp/127.0.0.1:0"
MODES = ("peer", "client", "router")
CONNECT_RETRY = {"period_init_ms": 250, "period_max_ms": 1000, "period_increase_factor": 2}

log = logging.getLogger(__name__)


class ZenohSetupError(RuntimeError):
    """The zenoh configuration is invalid or the session could not be opened."""


@dataclass(frozen=True)
class ZenohOptions:
    mode: str = "peer"
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    config_file: Path | None = None
    extra: dict = field(default_factory=dict)  # key -> JSON value, inserted last

    @classmethod
    def from_args(cls, args: argparse.Namespace, mode: str | None = None) -> ZenohOptions:
        return cls(
            mode=mode or getattr(args, "zenoh_mode", None) or "peer",
            connect=tuple(getattr(args, "zenoh_connect", None) or ()),
            listen=tuple(getattr(args, "zenoh_listen", None) or ()),
            config_file=getattr(args, "zenoh_config", None),
        )

    @property
    def automatic(self) -> bool:
        """No endpoint and no file: use the local rendezvous."""
        return not self.connect and not self.listen and self.config_file is None and self.mode == "peer"


def add_zenoh_args(parser: argparse.ArgumentParser, modes: tuple[str, ...] = ("peer", "client")) -> None:
    g = parser.add_argument_group("zenoh", "session setup (default: peer on loopback, no multicast)")
    g.add_argument(
        "--zenoh-connect",
        action="append",
        metavar="EP",
        help="endpoint to dial (repeatable; default: join or start the loopback hub tcp/127.0.0.1:7447)",
    )
    g.add_argument(
        "--zenoh-listen",
        action="append",
        metavar="EP",
        help="endpoint to listen on (repeatable; default: the loopback hub, if no one holds it)",
    )
    if len(modes) > 1:
        g.add_argument("--zenoh-mode", choices=modes, default=None, help="session mode (default peer)")
    g.add_argument("--zenoh-config", type=Path, metavar="FILE", help="Zenoh JSON5 config file (default: none)")


def check_endpoint(ep: str) -> str:
    """'tcp/127.0.0.1:7447' style: protocol/address:port (Zenoh's own parser has the last word)."""
    proto, sep, rest = ep.partition("/")
    if not sep or not proto or ":" not in rest:
        raise ZenohSetupError(f"zenoh endpoint {ep!r}: expected PROTOCOL/ADDRESS:PORT, e.g. tcp/127.0.0.1:7447")
    port = rest.rsplit(":", 1)[1].split("#", 1)[0]
    if not port.isdigit() or int(port) > 65535:
        raise ZenohSetupError(f"zenoh endpoint {ep!r}: port {port!r} is not a number in 0..65535")
    return ep


def rendezvous_port() -> int:
    text = os.environ.get(RENDEZVOUS_ENV, "")
    if not text:
        return LOCAL_RENDEZVOUS_PORT
    if not text.isdigit() or not 0 < int(text) < 65536:
        raise ZenohSetupError(f"{RENDEZVOUS_ENV}={text!r}: expected a TCP port number")
    return int(text)


def build_config(opts: ZenohOptions, *, rendezvous_owner: bool | None = None):
    """A zenoh.Config for `opts`; `rendezvous_owner` is decided here in automatic mode."""
    import zenoh

    if opts.mode not in MODES:
        raise ZenohSetupError(f"zenoh mode {opts.mode!r}: choose from {', '.join(MODES)}")
    for ep in (*opts.connect, *opts.listen):
        check_endpoint(ep)
    try:
        if opts.config_file is not None:
            if not Path(opts.config_file).is_file():
                raise ZenohSetupError(f"--zenoh-config {opts.config_file}: no such file")
            conf = zenoh.Config.from_file(str(opts.config_file))
        else:
            conf = zenoh.Config()
            conf.insert_json5("scouting/multicast/enabled", "false")
            # re-dial a missing peer/router within a second (zenoh's default backs off to 4 s)
            conf.insert_json5("connect/retry", json.dumps(CONNECT_RETRY))
        if opts.config_file is None or opts.mode != "peer":
            conf.insert_json5("mode", json.dumps(opts.mode))
        listen, connect = list(opts.listen), list(opts.connect)
        if opts.automatic:
            port = rendezvous_port()
            rv = f"tcp/127.0.0.1:{port}"
            owner = port_free(port, "tcp") if rendezvous_owner is None else rendezvous_owner
            listen, connect = ([rv], []) if owner else ([EPHEMERAL_LOOPBACK], [rv])
        if listen:
            conf.insert_json5("listen/endpoints", json.dumps(listen))
        elif opts.config_file is None:
            conf.insert_json5("listen/endpoints", json.dumps([] if opts.mode == "client" else [EPHEMERAL_LOOPBACK]))
        if connect:
            conf.insert_json5("connect/endpoints", json.dumps(connect))
        for k, v in opts.extra.items():
            conf.insert_json5(k, json.dumps(v))
    except ZenohSetupError:
        raise
    except Exception as exc:  # zenoh raises its own ZError for bad JSON5 / keys
        raise ZenohSetupError(f"zenoh configuration: {exc}") from None
    return conf


def open_session(opts: ZenohOptions):
    """Open a session; raises ZenohSetupError with a readable reason (bad endpoint, port in use...)."""
    import zenoh

    conf = build_config(opts)
    try:
        return zenoh.open(conf)
    except Exception as exc:
        if opts.automatic and "in use" in str(exc).lower():
            # lost the race for the rendezvous port: join it instead
            try:
                return zenoh.open(build_config(opts, rendezvous_owner=False))
            except Exception as exc2:
                exc = exc2
        raise ZenohSetupError(f"zenoh session ({describe(opts)}): {exc}") from None


def describe(opts: ZenohOptions) -> str:
    if opts.automatic:
        return f"peer, local rendezvous tcp/127.0.0.1:{rendezvous_port()}"
    parts = [opts.mode]
    if opts.listen:
        parts.append("listen " + ",".join(opts.listen))
    if opts.connect:
        parts.append("connect " + ",".join(opts.connect))
    if opts.config_file:
        parts.append(f"config {opts.config_file}")
    return ", ".join(parts)
