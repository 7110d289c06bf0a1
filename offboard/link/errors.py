"""Why setting up the link failed: one exception family, each message says what was heard."""

from __future__ import annotations


class LinkSetupError(RuntimeError):
    """The link to the vehicle could not be set up safely; the message says why."""


class VehicleNotFound(LinkSetupError):
    """No vehicle heartbeat arrived in time; the message says where and what was heard."""


class StreamError(LinkSetupError):
    """A telemetry stream the controller needs did not arrive; the message names it."""


class LinkConflict(LinkSetupError):
    """Another companion is on this vehicle or link."""
