"""Protocol versioning (docs/protocol.md §8).

Rules
-----
* ``major`` changes whenever an existing message changes its type id, size,
  layout or meaning. Peers with different majors refuse each other.
* ``minor`` changes when messages, enum members or flag bits are *added*.
  Peers with the same major interoperate: each ignores message types it does
  not know (the decoder counts them as ``unknown_types``) and tolerates
  unknown enum values; both use only the features of the lower minor.
* HELLO (0x1E) and HELLO_ACK (0x87) keep their type ids, sizes and 1.0
  fields in every version; a minor version may give one of their reserved
  bytes a meaning a lower minor ignores (1.1: HELLO_ACK byte 3,
  ``plan_blocks``).
"""

from __future__ import annotations

from typing import NamedTuple

from .errors import IncompatibleVersion

__all__ = ["ProtocolVersion", "PROTOCOL_VERSION", "is_compatible", "negotiate"]


class ProtocolVersion(NamedTuple):
    """A protocol version, ``major.minor`` (each 0 ... 255 on the wire)."""

    major: int
    minor: int

    def __str__(self) -> str:
        return f"{self.major}.{self.minor}"

    @classmethod
    def parse(cls, text: str) -> "ProtocolVersion":
        """``ProtocolVersion.parse("1.0") == ProtocolVersion(1, 0)``."""
        major, _, minor = text.partition(".")
        return cls(int(major), int(minor or 0))


PROTOCOL_VERSION = ProtocolVersion(1, 1)
"""The version this package implements."""


def is_compatible(a: tuple[int, int], b: tuple[int, int]) -> bool:
    """True if peers speaking ``a`` and ``b`` may talk (same major)."""
    return a[0] == b[0]


def negotiate(local: tuple[int, int], remote: tuple[int, int], *,
              local_role: str = "host", remote_role: str = "drive") -> ProtocolVersion:
    """Version both sides use, or refuse the peer.

    Parameters
    ----------
    local, remote : (major, minor)
        This side's and the peer's version.
    local_role, remote_role : str
        Names used in the error message.

    Returns
    -------
    ProtocolVersion
        ``(major, min(local.minor, remote.minor))``.

    Raises
    ------
    IncompatibleVersion
        The majors differ; the message names both versions, e.g.
        ``incompatible protocol version: host speaks 1.0, drive speaks 2.1
        (major versions must match)``.
    """
    local, remote = ProtocolVersion(*local), ProtocolVersion(*remote)
    if not is_compatible(local, remote):
        raise IncompatibleVersion(local, remote, local_role, remote_role)
    return ProtocolVersion(local.major, min(local.minor, remote.minor))
