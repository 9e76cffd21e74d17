"""The HELLO / HELLO_ACK handshake, both sides (docs/protocol.md §8).

Host::

    hello = make_hello(session=random 32-bit id)
    send hello every 100 ms until a HELLO_ACK arrives, then
    version = check_hello_ack(ack, hello)    # raises if refused

Drive::

    on HELLO:  ack = answer_hello(hello, my_constants_template)
               send ack; the session is open iff ack.accepted == 1
"""

from __future__ import annotations

from dataclasses import replace

from .errors import HandshakeError, IncompatibleVersion
from .messages import PLAN_BLOCK, Hello, HelloAck
from .version import PROTOCOL_VERSION, ProtocolVersion, is_compatible, negotiate

__all__ = ["make_hello", "answer_hello", "check_hello_ack", "plan_depth"]


def make_hello(session: int, version: tuple[int, int] = PROTOCOL_VERSION) -> Hello:
    """HELLO for a new session.

    Parameters
    ----------
    session : int
        Host-chosen id, 0 ... 2**32 - 1; pick a fresh random one per
        connection so that a HELLO_ACK of an earlier session is recognised.
    version : (major, minor), optional
        Version to announce (default: this package's).
    """
    return Hello(version_major=version[0], version_minor=version[1], session=session)


def answer_hello(hello: Hello, template: HelloAck,
                 version: tuple[int, int] = PROTOCOL_VERSION) -> HelloAck:
    """Drive side: the HELLO_ACK for a received HELLO.

    Parameters
    ----------
    hello : Hello
        As received.
    template : HelloAck
        The drive's constants (tick rate, scales, gains, limits, identity);
        its version, ``accepted`` and ``session`` fields are overwritten.
    version : (major, minor), optional
        The drive's version (default: this package's).

    Returns
    -------
    HelloAck
        ``accepted = 1`` iff the majors match; ``session`` echoed.
    """
    peer = (hello.version_major, hello.version_minor)
    return replace(template, version_major=version[0], version_minor=version[1],
                   accepted=int(is_compatible(version, peer)), session=hello.session)


def check_hello_ack(ack: HelloAck, hello: Hello,
                    version: tuple[int, int] | None = None) -> ProtocolVersion:
    """Host side: validate a HELLO_ACK against the HELLO it answers.

    Parameters
    ----------
    ack : HelloAck
        As received.
    hello : Hello
        The HELLO this side sent.
    version : (major, minor), optional
        This side's version; default: the one announced in ``hello``.

    Returns
    -------
    ProtocolVersion
        The version to speak (lower minor of the two).

    Raises
    ------
    HandshakeError
        ``ack.session`` is not ``hello.session`` (a stale answer): ignore it
        and keep waiting.
    IncompatibleVersion
        The drive's major differs, or the drive refused (``accepted == 0``);
        the message names both versions.
    """
    if version is None:
        version = (hello.version_major, hello.version_minor)
    if ack.session != hello.session:
        raise HandshakeError(f"HELLO_ACK for session {ack.session:#010x}, "
                             f"expected {hello.session:#010x}")
    remote = (ack.version_major, ack.version_minor)
    agreed = negotiate(version, remote, local_role="host", remote_role="drive")
    if ack.accepted != 1:
        raise IncompatibleVersion(ProtocolVersion(*version), ProtocolVersion(*remote),
                                  "host", "drive", "the drive refused the host's version")
    return agreed


def plan_depth(ack: HelloAck, version: tuple[int, int] = PROTOCOL_VERSION) -> int:
    """The plan depth [ticks] a session may use: ``plan_blocks × 16`` of the
    drive's HELLO_ACK when both sides speak 1.1 or later (the lower minor is
    used, §8), else 0 (no PLAN; a 1.0 drive's reserved byte is not read)."""
    if min(ack.version_minor, version[1]) < 1 or ack.version_major != version[0]:
        return 0
    return ack.plan_blocks * PLAN_BLOCK
