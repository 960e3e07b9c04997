"""The protocol's exception tree: one base class, one subclass per way the link can go wrong."""

from __future__ import annotations

__all__ = [
    "DeviceNotConnectedError",
    "DeviceRejectedError",
    "EncodeError",
    "FrameError",
    "HandshakeError",
    "LinkLostError",
    "PortOpenError",
    "ProtocolError",
    "ProtocolTimeoutError",
    "ServoCountMismatchError",
    "VersionMismatchError",
]


class ProtocolError(Exception):
    """Base class of everything the servo link raises."""


class FrameError(ProtocolError):
    """A frame failed to decode; ``reason`` is one of ``codec.DROP_REASONS``."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


class EncodeError(ProtocolError):
    """A message field does not fit its wire type."""


class HandshakeError(ProtocolError):
    """The device did not answer HELLO as the protocol requires."""


class VersionMismatchError(HandshakeError):
    """The device speaks another major protocol version; it will refuse to arm."""


class ServoCountMismatchError(HandshakeError):
    """The device drives another number of servos than the host's rig has; it cannot arm."""


class DeviceRejectedError(ProtocolError):
    """The device answered a command with NAK; ``code`` is the error code."""

    def __init__(self, code: int, message: str) -> None:
        super().__init__(message)
        self.code = code


class ProtocolTimeoutError(ProtocolError):
    """The device did not answer within the allotted time."""


class LinkLostError(ProtocolError):
    """The serial port went away (device unplugged, pty closed, read returned end of file)."""


class PortOpenError(LinkLostError):
    """The serial port could not be opened at all (no such device, no permission, held by
    another program): most often the user's wrong ``--port``, which commands report as bad
    input (exit 2)."""


class DeviceNotConnectedError(ProtocolError):
    """The link is used before ``connect()`` or after ``close()``."""
