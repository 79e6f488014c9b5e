"""The flight-controller link's own errors: each carries a one-line message for the CLI edge."""

from __future__ import annotations


class LinkError(RuntimeError):
    """The link cannot do what was asked: a connection string pymavlink cannot open, no heartbeat
    within the deadline, a parameter that never arrives, a missing hover thrust. ``str(err)`` is one
    line naming the cause; CLIs print it and exit non-zero, never a traceback."""


class SigningKeyError(LinkError):
    """A MAVLink 2 signing key or timestamp file that is missing, unsafe or malformed."""
