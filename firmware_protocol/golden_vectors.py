"""Golden byte vectors: the stored file both host and drive test against.

The data file ``firmware_protocol/golden/vectors.json`` lists, for every
message type (some more than once), the field values, the sequence number
and the exact frame bytes. Tests encode the fields and compare with the
stored hex, and decode the stored hex and compare with the fields -- so an
accidental layout change fails. A firmware port runs the same file through
its own codec.

The file is generated from :func:`build_cases` *once* per intended protocol
change, and reviewed like code::

    python -m firmware_protocol.golden_vectors --write   # regenerate
    python -m firmware_protocol.golden_vectors --check   # compare, exit 1 on drift
"""

from __future__ import annotations

import argparse
import json
import sys
from importlib import resources
from pathlib import Path
from typing import Any, NamedTuple

from .constants import HEADER_SIZE, MAX_PAYLOAD, SYNC
from .crc import CRC16_CHECK, CRC16_INIT, CRC16_POLY
from .framing import encode_frame
from .messages import (REGISTRY, Camera, ClearFault, Disable, Enable, Estop, Fault,
                       Hello, HelloAck, Message, Plan, Sensor, Setpoint, Status)
from .codes import DriveState, FaultCode, FaultFlag, PlanFlag, SensorFlag
from .version import PROTOCOL_VERSION

__all__ = ["GoldenVector", "golden_path", "load_golden_vectors", "load_golden_file",
           "build_cases", "build_document", "message_from_fields"]

_BY_NAME = {cls.NAME: cls for cls in REGISTRY.values()}


class GoldenVector(NamedTuple):
    """One stored vector."""

    case: str
    """Unique label, e.g. ``"SENSOR/enabled"``."""
    name: str
    """Message NAME."""
    seq: int
    fields: dict[str, Any]
    frame: bytes


def golden_path() -> Path:
    """Path of the packaged ``golden/vectors.json``."""
    return Path(str(resources.files("firmware_protocol") / "golden" / "vectors.json"))


def load_golden_file(path: Path | None = None) -> dict[str, Any]:
    """The parsed JSON document."""
    with open(path or golden_path(), encoding="utf-8") as fh:
        return json.load(fh)


def load_golden_vectors(path: Path | None = None) -> list[GoldenVector]:
    """All stored vectors, frames as bytes."""
    doc = load_golden_file(path)
    return [GoldenVector(v["case"], v["name"], v["seq"], _fields(v["fields"]),
                         bytes.fromhex(v["frame_hex"])) for v in doc["vectors"]]


def _fields(fields: dict[str, Any]) -> dict[str, Any]:
    """Stored fields as the message holds them (an array, a JSON list, is a tuple)."""
    return {k: tuple(v) if isinstance(v, list) else v for k, v in fields.items()}


def message_from_fields(name: str, fields: dict[str, Any]) -> Message:
    """Build a message from its NAME and a field dict (as stored in the file;
    an array is a JSON list)."""
    return _BY_NAME[name](**_fields(fields))


_ACK = HelloAck(
    version_major=PROTOCOL_VERSION.major, version_minor=PROTOCOL_VERSION.minor,
    accepted=1, session=0xC0FFEE01, device_serial=20240117, device_name="RASID-1",
    tick_rate_hz=1000, pd_rate_hz=10000, encoder_nm_per_count=1000,
    accel_ng_per_lsb=122070, accel_range_mg=4000, watchdog_ticks=5,
    force_limit_mn=100_000, kp_n_per_m=250000.0, kd_ns_per_m=1500.0,
    travel_min_counts=-5000, travel_max_counts=65000,
    camera_rate_mhz=30000, camera_delay_us=25000, plan_blocks=32)


def build_cases() -> list[tuple[str, int, Message]]:
    """(case, seq, message) for every vector; every message type appears."""
    return [
        ("HELLO/v1.0", 0, Hello(version_major=1, version_minor=0, session=0xC0FFEE01)),
        ("HELLO/v2.7", 1, Hello(version_major=2, version_minor=7, session=0x00000001)),
        ("ENABLE", 2, Enable(session=0xC0FFEE01)),
        ("DISABLE", 3, Disable()),
        ("CLEAR_FAULT", 4, ClearFault(session=0xC0FFEE01)),
        ("SETPOINT/positive", 5, Setpoint(for_tick=1234, position_counts=55000,
                                          force_ff_mn=12500)),
        ("SETPOINT/negative-wrapped", 0xFFFF,
         Setpoint(for_tick=0xFFFFFFFF, position_counts=-123456, force_ff_mn=-100000)),
        ("SETPOINT/scheduled", 6, Setpoint(for_tick=2000, position_counts=31415,
                                           force_ff_mn=-2718, apply_tick=2004)),
        ("ESTOP", 7, Estop()),
        ("PLAN/full", 8, Plan.of_targets(2007, [31415 + 40 * j - j * j for j in range(28)])),
        ("PLAN/short-negative", 9, Plan.of_targets(0xFFFFFFFE, [-5000, -5000 - 32767, -5000 + 32767])),
        ("PLAN/truncate", 10, Plan.of_targets(2300, [], flags=PlanFlag.REPLACE)),
        ("HELLO_ACK/accepted", 0, _ACK),
        ("HELLO_ACK/v1.0-no-plan", 2, HelloAck(**{**_ACK.to_dict(), "version_minor": 0,
                                                 "plan_blocks": 0})),
        ("HELLO_ACK/refused", 1, HelloAck(**{**_ACK.to_dict(), "version_major": 2,
                                           "version_minor": 1, "accepted": 0,
                                           "device_name": "RASID-X8"})),
        ("SENSOR/enabled", 1000, Sensor(
            tick=1235, encoder_counts=27500, accel_raw=-1638,
            state=DriveState.ENABLED,
            flags=SensorFlag.SETPOINT_VALID | SensorFlag.FORCE_SATURATED,
            fault_flags=0, sp_applied_tick=1235, sp_for_tick=1234, force_mn=-99875,
            force_mean_mn=-97250)),
        ("SENSOR/fault-extremes", 0xFFFE, Sensor(
            tick=0xFFFFFFFF, encoder_counts=-0x80000000, accel_raw=0x7FFFFFFF,
            state=DriveState.FAULT, flags=0,
            fault_flags=FaultFlag.WATCHDOG | FaultFlag.ESTOP,
            sp_applied_tick=0xFFFFFFF0, sp_for_tick=0xFFFFFFEE, force_mn=0,
            force_mean_mn=-0x80000000)),
        ("SENSOR/on-plan", 1003, Sensor(
            tick=2010, encoder_counts=31800, accel_raw=2047, state=DriveState.ENABLED,
            flags=SensorFlag.SETPOINT_VALID | SensorFlag.ON_PLAN, fault_flags=0,
            sp_applied_tick=1990, sp_for_tick=1984, force_mn=4500, force_mean_mn=4410)),
        ("CAMERA/detected", 42, Camera(capture_tick=1200, tip_um=54987, quality=230,
                                       frame_index=36)),
        ("CAMERA/no-detection", 43, Camera(capture_tick=1233, tip_um=0, quality=0,
                                           frame_index=0xFFFF)),
        ("FAULT/watchdog", 1001, Fault(tick=1240, code=FaultCode.WATCHDOG,
                                       fault_flags=FaultFlag.WATCHDOG,
                                       detail="no setpoint for 5 ticks")),
        ("FAULT/detail-full-length", 1002, Fault(
            tick=77, code=FaultCode.INTERNAL,
            fault_flags=FaultFlag.INTERNAL | FaultFlag.OVERCURRENT,
            detail="x" * 16 + "0123456789ABCDEF")),
        ("STATUS", 1100, Status(tick=100000, rx_frames=99950, rx_bytes_invalid=17,
                                rx_crc_errors=2, rx_unknown_types=1, rx_seq_gaps=3,
                                late_setpoints=4, missed_setpoints=9, watchdog_trips=1,
                                rejected_commands=2, faults_total=1, plan_fill=287)),
    ]


def _plain(value: Any) -> Any:
    if isinstance(value, tuple):
        return [int(v) for v in value]
    return int(value) if isinstance(value, int) else value


def build_document() -> dict[str, Any]:
    """The whole JSON document for :func:`build_cases`."""
    vectors = []
    for case, seq, msg in build_cases():
        frame = encode_frame(msg, seq)
        vectors.append({
            "case": case,
            "name": msg.NAME,
            "type_id": f"0x{msg.TYPE_ID:02X}",
            "seq": seq,
            "fields": {k: _plain(v) for k, v in msg.to_dict().items()},
            "payload_hex": frame[HEADER_SIZE:-2].hex(),
            "frame_hex": frame.hex(),
        })
    return {
        "description": "Golden frames of the RASID wire protocol (docs/protocol.md). "
                       "encode(fields, seq) must equal frame_hex; decoding frame_hex "
                       "must give seq and fields. Hex is lower-case, wire order.",
        "protocol_version": str(PROTOCOL_VERSION),
        "crc": {"name": "CRC-16/CCITT-FALSE", "width": 16,
                "poly": f"0x{CRC16_POLY:04X}", "init": f"0x{CRC16_INIT:04X}",
                "refin": False, "refout": False, "xorout": "0x0000",
                "check_input_ascii": "123456789", "check": f"0x{CRC16_CHECK:04X}",
                "covers": "sync through last payload byte", "byte_order": "little-endian"},
        "frame": {"sync_hex": SYNC.hex(), "header_size": HEADER_SIZE, "crc_size": 2,
                  "max_payload": MAX_PAYLOAD},
        "vectors": vectors,
    }


def _dumps(doc: dict[str, Any]) -> str:
    return json.dumps(doc, indent=2) + "\n"


def main(argv: list[str] | None = None) -> int:
    """CLI: ``--write`` regenerates the file, ``--check`` reports drift."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--write", action="store_true", help="regenerate the file")
    group.add_argument("--check", action="store_true", help="exit 1 if it differs")
    parser.add_argument("--path", type=Path, default=None)
    args = parser.parse_args(argv)
    path = args.path or golden_path()
    text = _dumps(build_document())
    if args.write:
        path.write_text(text, encoding="utf-8")
        print(f"wrote {path}")
        return 0
    same = path.exists() and path.read_text(encoding="utf-8") == text
    print(f"{path}: {'up to date' if same else 'DIFFERS from build_cases()'}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
