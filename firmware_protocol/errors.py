"""Exceptions of the wire protocol package.

Everything raised on purpose by :mod:`firmware_protocol` derives from
:class:`ProtocolError`, so a caller can catch the whole package with one
``except`` clause. Where a builtin describes the failure too, the exception
also derives from it (``EncodeError`` is a ``ValueError``), so generic code
that catches builtins keeps working -- the python-control convention.

:class:`firmware_protocol.framing.FrameDecoder.feed` never raises any of these:
a streaming receiver counts bad input instead.
"""

from __future__ import annotations

__all__ = [
    "ProtocolError",
    "EncodeError",
    "DecodeError",
    "UnknownMessageType",
    "HandshakeError",
    "IncompatibleVersion",
]


class ProtocolError(Exception):
    """Root of every exception raised by :mod:`firmware_protocol`."""


class EncodeError(ProtocolError, ValueError):
    """A message or frame cannot be encoded: a field is out of its wire range.

    The message names the message, the field, its wire type and the allowed
    range, e.g. ``SENSOR.state = 300 does not fit uint8 [0, 255]``.
    """


class DecodeError(ProtocolError, ValueError):
    """A single, complete frame or payload given to a strict decoder is invalid.

    Raised only by the one-shot helpers (:meth:`Message.decode`,
    :func:`firmware_protocol.framing.decode_frame`); the streaming decoder
    counts the same conditions instead of raising.
    """


class UnknownMessageType(ProtocolError, LookupError):
    """A message type id is not defined by this protocol version."""


class HandshakeError(ProtocolError):
    """The HELLO / HELLO_ACK exchange failed (e.g. a stale session id)."""


class IncompatibleVersion(HandshakeError, ValueError):
    """The peer speaks a protocol version this side refuses.

    Parameters
    ----------
    local, remote : ProtocolVersion
        The version of this side and of the peer.
    local_role, remote_role : str
        Human names of the two sides, e.g. ``"host"`` and ``"drive"``.
    reason : str
        Why the pair is refused.

    Attributes
    ----------
    local, remote : ProtocolVersion
        As given, for programmatic handling.
    """

    def __init__(self, local, remote, local_role: str = "host",
                 remote_role: str = "drive",
                 reason: str = "major versions must match") -> None:
        self.local = local
        self.remote = remote
        self.local_role = local_role
        self.remote_role = remote_role
        super().__init__(
            f"incompatible protocol version: {local_role} speaks "
            f"{local[0]}.{local[1]}, {remote_role} speaks "
            f"{remote[0]}.{remote[1]} ({reason})"
        )
