"""Version negotiation and the HELLO / HELLO_ACK handshake."""

import pytest

from firmware_protocol import (PROTOCOL_VERSION, HandshakeError, Hello, HelloAck,
                               IncompatibleVersion, ProtocolError, ProtocolVersion,
                               answer_hello, check_hello_ack, make_hello, negotiate)
from firmware_protocol.golden_vectors import message_from_fields, load_golden_vectors

DRIVE_TEMPLATE = next(message_from_fields(v.name, v.fields) for v in load_golden_vectors()
                      if v.case == "HELLO_ACK/accepted")


def test_same_major_negotiates_the_lower_minor():
    assert negotiate((1, 3), (1, 1)) == ProtocolVersion(1, 1)
    assert negotiate((1, 0), (1, 7)) == (1, 0)


def test_different_major_is_refused_with_both_versions_named():
    with pytest.raises(IncompatibleVersion) as info:
        negotiate((1, 0), (2, 3))
    text = str(info.value)
    assert "host speaks 1.0" in text and "drive speaks 2.3" in text
    assert info.value.local == (1, 0) and info.value.remote == (2, 3)
    assert isinstance(info.value, ValueError) and isinstance(info.value, ProtocolError)


def test_handshake_with_a_compatible_drive_succeeds():
    hello = make_hello(session=0xDEADBEEF)
    ack = answer_hello(hello, DRIVE_TEMPLATE)
    assert ack.accepted == 1 and ack.session == 0xDEADBEEF
    assert (ack.version_major, ack.version_minor) == PROTOCOL_VERSION
    assert check_hello_ack(ack, hello) == PROTOCOL_VERSION
    # the drive's constants are passed through untouched
    assert ack.kp_n_per_m == DRIVE_TEMPLATE.kp_n_per_m
    assert ack.force_limit_mn == 100_000


def test_drive_refuses_a_host_of_another_major_and_the_host_error_names_both():
    hello = make_hello(session=7, version=(2, 0))
    ack = answer_hello(hello, DRIVE_TEMPLATE)            # drive speaks 1.0
    assert ack.accepted == 0
    with pytest.raises(IncompatibleVersion, match=r"host speaks 2\.0, drive speaks 1\.1"):
        check_hello_ack(ack, hello)


def test_host_refuses_a_drive_of_another_major_even_if_it_claims_acceptance():
    hello = make_hello(session=7)
    ack = HelloAck(**{**DRIVE_TEMPLATE.to_dict(), "version_major": 3, "version_minor": 4,
                      "accepted": 1, "session": 7})
    with pytest.raises(IncompatibleVersion, match=r"host speaks 1\.1, drive speaks 3\.4"):
        check_hello_ack(ack, hello)


def test_refusal_by_a_same_major_drive_is_reported_as_incompatible():
    hello = make_hello(session=7)
    ack = HelloAck(**{**DRIVE_TEMPLATE.to_dict(), "accepted": 0, "session": 7})
    with pytest.raises(IncompatibleVersion, match="refused"):
        check_hello_ack(ack, hello)


def test_stale_hello_ack_of_another_session_is_a_handshake_error():
    hello = make_hello(session=1)
    ack = answer_hello(make_hello(session=2), DRIVE_TEMPLATE)
    with pytest.raises(HandshakeError, match="session") as info:
        check_hello_ack(ack, hello)
    assert not isinstance(info.value, IncompatibleVersion)


def test_hello_layout_is_frozen_for_all_versions():
    # docs/protocol.md §8: HELLO and HELLO_ACK never change.
    assert (Hello.TYPE_ID, Hello.SIZE, HelloAck.TYPE_ID, HelloAck.SIZE) == (0x1E, 8, 0x87, 64)
    assert [s.offset for s in Hello.FIELDS[:2]] == [0, 1]
    assert [s.offset for s in HelloAck.FIELDS[:3]] == [0, 1, 2]


def test_version_parses_and_prints():
    assert ProtocolVersion.parse("1.2") == (1, 2)
    assert str(ProtocolVersion(4, 5)) == "4.5"
