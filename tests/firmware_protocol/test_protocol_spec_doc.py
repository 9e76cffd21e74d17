"""docs/protocol.md is the spec: its generated part must equal the code."""

from pathlib import Path

from firmware_protocol import REGISTRY
from firmware_protocol.golden_vectors import load_golden_vectors
from firmware_protocol.spec import all_sections, generated_block

DOC = (Path(__file__).resolve().parents[2] / "docs" / "protocol.md").read_text(encoding="utf-8")


def test_generated_message_section_of_the_spec_matches_the_code():
    # On failure: python -m firmware_protocol.spec --update docs/protocol.md
    assert generated_block(DOC) == all_sections()


def test_spec_has_a_byte_diagram_or_empty_note_for_every_message():
    block = generated_block(DOC)
    for cls in REGISTRY.values():
        assert f"#### {cls.NAME} (0x{cls.TYPE_ID:02X}" in block
        assert f"LEN = {cls.SIZE}" in block


def test_spec_states_the_crc_parameters_and_check_value():
    for text in ("CRC-16/CCITT-FALSE", "0x1021", "0xFFFF", "0x29B1", "little-endian"):
        assert text in DOC


def test_spec_example_frame_is_the_golden_vector():
    vec = next(v for v in load_golden_vectors() if v.case == "SETPOINT/positive")
    assert vec.frame.hex() in DOC
    assert " ".join(f"{b:02x}" for b in vec.frame[:2]) in DOC
