"""Generated parts of docs/protocol.md: message catalogue, layouts, codes.

docs/protocol.md embeds :func:`all_sections` verbatim between the markers
``<!-- BEGIN GENERATED -->`` and ``<!-- END GENERATED -->``, and a test
checks that it still does, so the spec cannot drift from the code::

    python -m firmware_protocol.spec                            # print it
    python -m firmware_protocol.spec --update docs/protocol.md  # rewrite the block
"""

from __future__ import annotations

from enum import Enum

from .codes import MEANING, Direction, DriveState, FaultCode, FaultFlag, PlanFlag, SensorFlag
from .constants import OVERHEAD
from .layout import byte_diagram, layout_table
from .messages import REGISTRY, Message

__all__ = ["catalogue_table", "message_section", "codes_section", "all_sections",
           "BEGIN_MARKER", "END_MARKER", "generated_block", "replace_generated_block"]

BEGIN_MARKER = "<!-- BEGIN GENERATED -->"
END_MARKER = "<!-- END GENERATED -->"


def catalogue_table() -> str:
    """Markdown table: type id, name, direction, payload and frame sizes."""
    out = ["| type id | message | direction | payload bytes | frame bytes |",
           "|---|---|---|---:|---:|"]
    for type_id in sorted(REGISTRY):
        cls = REGISTRY[type_id]
        arrow = "host → drive" if cls.DIRECTION is Direction.HOST_TO_DRIVE else "drive → host"
        out.append(f"| 0x{type_id:02X} | {cls.NAME} | {arrow} | {cls.SIZE} | "
                   f"{cls.SIZE + OVERHEAD} |")
    return "\n".join(out)


def _description(cls: type[Message]) -> str:
    return cls.DESCRIPTION.replace("``", "`")


def message_section(cls: type[Message]) -> str:
    """Description, byte diagram (fenced) and field table of one message."""
    head = f"#### {cls.NAME} (0x{cls.TYPE_ID:02X}, class `{cls.__name__}`)\n\n{_description(cls)}"
    if not cls.FIELDS:
        return f"{head}\n\nPayload: none (LEN = 0, frame {OVERHEAD} bytes)."
    return (f"{head}\n\nPayload: {cls.SIZE} bytes (LEN = {cls.SIZE}, frame "
            f"{cls.SIZE + OVERHEAD} bytes).\n\n```text\n{byte_diagram(cls.FIELDS)}\n```"
            f"\n\n{layout_table(cls.FIELDS)}")


def _enum_table(enum: type[Enum], wire: str, hex_digits: int = 0) -> str:
    out = [f"`{enum.__name__}` ({wire})", "", "| value | name | meaning |", "|---:|---|---|"]
    for member in enum:
        value = f"0x{member.value:0{hex_digits}X}" if hex_digits else str(member.value)
        out.append(f"| {value} | {member.name} | {MEANING[enum][member.name]} |")
    return "\n".join(out)


def codes_section() -> str:
    """Tables of every enumeration used on the wire."""
    return "\n\n".join([
        _enum_table(DriveState, "SENSOR.state, uint8"),
        _enum_table(FaultCode, "FAULT.code, uint16"),
        _enum_table(FaultFlag, "SENSOR.fault_flags and FAULT.fault_flags, uint16 bits", 4),
        _enum_table(SensorFlag, "SENSOR.flags, uint8 bits", 2),
        _enum_table(PlanFlag, "PLAN.flags, uint8 bits (1.1)", 2),
    ])


def all_sections() -> str:
    """Everything generated, as it appears in docs/protocol.md."""
    parts = ["### Catalogue", catalogue_table(), "### Layouts"]
    parts += [message_section(REGISTRY[t]) for t in REGISTRY]
    parts += ["### Codes", codes_section()]
    return "\n\n".join(parts)


def generated_block(doc: str) -> str:
    """Text between the markers of a document (without the marker lines)."""
    start = doc.index(BEGIN_MARKER) + len(BEGIN_MARKER)
    return doc[start:doc.index(END_MARKER, start)].strip("\n")


def replace_generated_block(doc: str) -> str:
    """``doc`` with the text between the markers replaced by :func:`all_sections`."""
    start = doc.index(BEGIN_MARKER) + len(BEGIN_MARKER)
    end = doc.index(END_MARKER, start)
    return doc[:start] + "\n" + all_sections() + "\n" + doc[end:]


def main(argv: list[str] | None = None) -> int:
    """CLI: print the generated part, or rewrite it in a document."""
    import argparse
    from pathlib import Path

    parser = argparse.ArgumentParser(description="generated part of docs/protocol.md")
    parser.add_argument("--update", type=Path, metavar="DOC",
                        help="rewrite the block between the markers of DOC")
    args = parser.parse_args(argv)
    if args.update is None:
        print(all_sections())
        return 0
    text = args.update.read_text(encoding="utf-8")
    args.update.write_text(replace_generated_block(text), encoding="utf-8")
    print(f"updated {args.update}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
