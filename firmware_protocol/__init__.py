"""Binary wire protocol shared by the rasidctl host and the RASID drive.

Pure codec: no I/O, no asyncio, no dependency on ``rasidctl`` or
``sim_device``. The specification is docs/protocol.md; the layouts live in
:mod:`firmware_protocol.messages` and nowhere else.

Typical use (host side)::

    from firmware_protocol import (Direction, FrameDecoder, FrameEncoder,
                                   Sensor, Setpoint)

    rx = FrameDecoder(direction=Direction.DRIVE_TO_HOST)
    tx = FrameEncoder()
    for frame in rx.feed(chunk):            # never raises
        if isinstance(frame.message, Sensor):
            ...
            link.write(tx.encode(Setpoint(for_tick=frame.message.tick,
                                          position_counts=r)))
"""

from .codes import (Direction, DriveState, FaultCode, FaultFlag, PlanFlag, SensorFlag,
                    describe_code, fault_flag)
from .constants import MAX_FRAME_SIZE, MAX_PAYLOAD, OVERHEAD, SYNC
from .crc import CRC16_CHECK, crc16
from .errors import (DecodeError, EncodeError, HandshakeError, IncompatibleVersion,
                     ProtocolError, UnknownMessageType)
from .framing import (DecoderStats, Frame, FrameDecoder, FrameEncoder, decode_frame,
                      encode_frame)
from .handshake import answer_hello, check_hello_ack, make_hello, plan_depth
from .messages import (PLAN_BLOCK, PLAN_ENTRIES, REGISTRY, Camera, ClearFault, Disable, Enable,
                       Estop, Fault, Hello, HelloAck, Message, Plan, Sensor, Setpoint, Status,
                       message_class)
from .sequence import SeqEvent, SequenceCounter, SequenceTracker, tick_delta, wrap_delta
from .validity import SensorLimits, hello_ack_problems, out_of_range
from .version import PROTOCOL_VERSION, ProtocolVersion, is_compatible, negotiate

__all__ = [
    # messages
    "Message", "REGISTRY", "message_class",
    "Hello", "Enable", "Disable", "ClearFault", "Setpoint", "Estop", "Plan",
    "HelloAck", "Sensor", "Camera", "Fault", "Status", "PLAN_ENTRIES", "PLAN_BLOCK",
    # codes
    "Direction", "DriveState", "FaultCode", "FaultFlag", "SensorFlag", "PlanFlag",
    "fault_flag", "describe_code",
    # framing
    "Frame", "FrameDecoder", "FrameEncoder", "DecoderStats",
    "encode_frame", "decode_frame",
    "SYNC", "OVERHEAD", "MAX_PAYLOAD", "MAX_FRAME_SIZE",
    "crc16", "CRC16_CHECK",
    # sequence numbers and ticks
    "SequenceTracker", "SequenceCounter", "SeqEvent", "tick_delta", "wrap_delta",
    # versions and handshake
    "PROTOCOL_VERSION", "ProtocolVersion", "is_compatible", "negotiate",
    "make_hello", "answer_hello", "check_hello_ack", "plan_depth",
    # valid ranges of wire values
    "out_of_range", "hello_ack_problems", "SensorLimits",
    # errors
    "ProtocolError", "EncodeError", "DecodeError", "UnknownMessageType",
    "HandshakeError", "IncompatibleVersion",
]
