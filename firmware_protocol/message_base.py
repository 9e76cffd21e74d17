"""The message machinery: the ``Message`` base, :func:`register` and the registry.

:func:`register` derives a message class's struct, size, field table and byte
diagram from its :func:`~firmware_protocol.layout.wire` declarations and
enters it in :data:`REGISTRY`; the declarations themselves are in
:mod:`firmware_protocol.messages`, the one source of truth for the layouts.
"""

from __future__ import annotations

import inspect
import struct
from dataclasses import fields
from operator import attrgetter
from typing import Any, ClassVar, TypeVar

from .codes import Direction, DriveState, FaultCode, FaultFlag, PlanFlag, SensorFlag, describe_code
from .constants import INVALID_TYPE_IDS, MAX_PAYLOAD, OVERHEAD
from .errors import DecodeError, EncodeError, UnknownMessageType
from .layout import FieldSpec, build_layout, byte_diagram, layout_table

__all__ = ["Message", "register", "REGISTRY", "message_class", "encode_error"]

M = TypeVar("M", bound="Message")

REGISTRY: dict[int, type["Message"]] = {}
"""Type id -> message class, for every message of this protocol version."""


class Message:
    """Base of all messages. Subclasses are created with :func:`register`,
    which sets the class attributes below.

    Attributes
    ----------
    TYPE_ID : int
        The TYPE byte of the frame.
    NAME : str
        Upper-case protocol name, e.g. ``"SENSOR"``.
    DESCRIPTION : str
        The hand-written part of the class docstring (meaning, not layout).
    DIRECTION : Direction
        Who sends it.
    SIZE : int
        Payload size in bytes (exact; a frame with another LEN is invalid).
    FIELDS : tuple of FieldSpec
        Derived layout, in wire order.
    PAYLOAD_STRUCT : struct.Struct
        Little-endian payload struct.
    FRAME_STRUCT : struct.Struct
        Header + payload struct (everything the CRC covers).
    """

    __slots__ = ()
    TYPE_ID: ClassVar[int]
    NAME: ClassVar[str]
    DESCRIPTION: ClassVar[str]
    DIRECTION: ClassVar[Direction]
    SIZE: ClassVar[int]
    FIELDS: ClassVar[tuple[FieldSpec, ...]]
    PAYLOAD_STRUCT: ClassVar[struct.Struct]
    FRAME_STRUCT: ClassVar[struct.Struct]

    # Installed by register(): msg -> tuple of values as struct packs them.
    _values: ClassVar[Any]

    def wire_values(self) -> tuple:
        """Field values in wire order, text fields as bytes (struct input)."""
        return self._values(self)

    @classmethod
    def from_wire_values(cls: type[M], values: tuple) -> M:  # pragma: no cover
        """Message from the tuple ``struct.unpack`` returns (text as bytes).

        Installed per class by :func:`register`; never raises for a tuple of
        the right length.
        """
        raise NotImplementedError

    def encode(self) -> bytes:
        """Payload bytes of this message (no frame header, no CRC).

        Raises
        ------
        EncodeError
            A field does not fit its wire type; the error names the field.
        """
        try:
            return self.PAYLOAD_STRUCT.pack(*self.wire_values())
        except (struct.error, OverflowError, TypeError) as exc:
            raise encode_error(self, exc) from None

    @classmethod
    def decode(cls: type[M], payload: bytes) -> M:
        """Message from its payload bytes (strict).

        Raises
        ------
        DecodeError
            ``len(payload) != cls.SIZE``.
        """
        if len(payload) != cls.SIZE:
            raise DecodeError(
                f"{cls.NAME} payload must be {cls.SIZE} bytes, got {len(payload)}")
        return cls.from_wire_values(cls.PAYLOAD_STRUCT.unpack(payload))

    def to_dict(self) -> dict[str, Any]:
        """Field name -> value, in wire order (JSON-friendly)."""
        return {s.name: getattr(self, s.name) for s in self.FIELDS}

    def describe(self) -> str:
        """One-line, human-readable form with enum names (for post-mortems)."""
        parts = []
        enums = _ENUM_BY_CLASS.get(self.NAME, _ENUM_FIELDS)
        for s in self.FIELDS:
            value = getattr(self, s.name)
            enum = enums.get(s.name)
            text = describe_code(enum, value) if enum else repr(value)
            parts.append(f"{s.name}={text}")
        return f"{self.NAME}(" + ", ".join(parts) + ")"


_ENUM_FIELDS = {"state": DriveState, "code": FaultCode, "flags": SensorFlag,
                "fault_flags": FaultFlag}
_ENUM_BY_CLASS = {"PLAN": {"flags": PlanFlag}}


def encode_error(msg: Message, exc: BaseException) -> EncodeError:
    """EncodeError naming the first field of ``msg`` outside its wire range."""
    for s in msg.FIELDS:
        value = getattr(msg, s.name)
        if s.kind == "int":
            if not isinstance(value, int):
                return EncodeError(f"{msg.NAME}.{s.name} = {value!r} is not an "
                                   f"integer ({s.wire_type})")
            if not s.lo <= value <= s.hi:
                return EncodeError(f"{msg.NAME}.{s.name} = {value} does not fit "
                                   f"{s.wire_type} [{s.lo}, {s.hi}]")
        elif s.kind == "array":
            if not isinstance(value, tuple) or len(value) != s.count:
                return EncodeError(f"{msg.NAME}.{s.name} must be a tuple of {s.count} integers "
                                   f"({s.wire_type}), got {value!r}"[:200])
            for index, item in enumerate(value):
                if not isinstance(item, int) or not s.lo <= item <= s.hi:
                    return EncodeError(f"{msg.NAME}.{s.name}[{index}] = {item!r} does not fit "
                                       f"{s.wire_type.split('[')[0]} [{s.lo}, {s.hi}]")
        elif s.kind == "float":
            if not isinstance(value, (int, float)):
                return EncodeError(f"{msg.NAME}.{s.name} = {value!r} is not a number")
            if abs(value) > s.hi and value == value and abs(value) != float("inf"):
                return EncodeError(f"{msg.NAME}.{s.name} = {value} overflows float32")
    return EncodeError(f"cannot encode {msg.NAME}: {exc}")


def _text_encoder(cls_name: str, spec: FieldSpec):
    def to_bytes(value: Any) -> bytes:
        if not isinstance(value, str):
            raise EncodeError(f"{cls_name}.{spec.name} must be str, got {value!r}")
        try:
            raw = value.encode("ascii")
        except UnicodeEncodeError:
            raise EncodeError(f"{cls_name}.{spec.name} = {value!r} is not ASCII") from None
        if len(raw) > spec.size or b"\0" in raw:
            raise EncodeError(f"{cls_name}.{spec.name} = {value!r}: at most "
                              f"{spec.size} ASCII characters, no NUL")
        return raw
    return to_bytes


def _text_decode(raw: bytes) -> str:
    return raw.split(b"\0", 1)[0].decode("ascii", "replace")


def _check_type_id(cls: type[Message]) -> int:
    """The class's ``TYPE_ID``, checked to be a byte, not reserved and not yet registered.

    Raises
    ------
    ValueError
        The id is out of range, reserved or already used by another class.
    """
    type_id = cls.TYPE_ID
    if not 0 <= type_id <= 0xFF or type_id in INVALID_TYPE_IDS:
        raise ValueError(f"{cls.__name__}: invalid type id {type_id:#04x}")
    if type_id in REGISTRY:
        raise ValueError(f"{cls.__name__}: type id {type_id:#04x} already used "
                         f"by {REGISTRY[type_id].__name__}")
    return type_id


def _payload_layout(cls: type[Message]) -> tuple[str, tuple[FieldSpec, ...], struct.Struct]:
    """The struct format (no byte order), the field table and the payload struct of the
    class's wire fields.

    Raises
    ------
    ValueError
        The payload is longer than :data:`~firmware_protocol.constants.MAX_PAYLOAD`.
    """
    fmt, specs = build_layout(fields(cls))
    payload = struct.Struct("<" + fmt)
    if payload.size > MAX_PAYLOAD:
        raise ValueError(f"{cls.__name__}: payload {payload.size} > {MAX_PAYLOAD}")
    return fmt, specs, payload


def _field_getter(names: list[str]):
    """``msg -> tuple`` of the named attributes, in order (``()`` without fields)."""
    if not names:
        def values(msg):
            return ()
    elif len(names) == 1:
        getter = attrgetter(names[0])

        def values(msg):
            return (getter(msg),)
    else:
        values = attrgetter(*names)
    return values


def _text_codec(cls: type[M], names: list[str], text: list, keywords: bool, plain):
    """``(values, make)`` of a message with text fields: ``plain``'s values with each text
    field encoded by its ``(index, to_bytes)`` in ``text``, and the message from the
    struct's values with those fields decoded."""
    def values(msg):
        out = list(plain(msg))
        for i, to_bytes in text:
            out[i] = to_bytes(out[i])
        return tuple(out)

    text_idx = [i for i, _ in text]

    def make(values_):
        v = list(values_)
        for i in text_idx:
            v[i] = _text_decode(v[i])
        if keywords:  # a keyword-only field sits between positional ones on the wire
            return cls(**dict(zip(names, v)))
        return cls(*v)
    return values, make


def _array_codec(cls: type[M], names: list[str], arrays: list, grouped):
    """``(values, make)`` of a message with array fields: ``grouped``'s values with each
    array field (``(index, count)`` in ``arrays``) flattened for struct, and the message
    from the struct's values with those regrouped into tuples."""
    array_at = dict(arrays)

    def values(msg):
        out = []
        for i, value in enumerate(grouped(msg)):
            if i in array_at:
                if not isinstance(value, tuple) or len(value) != array_at[i]:
                    raise TypeError(f"{names[i]} must be a tuple of {array_at[i]} integers")
                out.extend(value)
            else:
                out.append(value)
        return tuple(out)

    def make(values_):
        out, j = [], 0
        for i in range(len(names)):
            n = array_at.get(i)
            if n is None:
                out.append(values_[j])
                j += 1
            else:
                out.append(tuple(values_[j:j + n]))
                j += n
        return cls(*out)
    return values, make


def _plain_make(cls: type[M], names: list[str], keywords: bool):
    """The message from the struct's values, one per field, when no field needs converting."""
    if keywords:
        def make(values_):  # a keyword-only field sits between positional ones on the wire
            return cls(**dict(zip(names, values_)))
    else:
        def make(values_):
            return cls(*values_)
    return make


def _codec(cls: type[M], specs: tuple[FieldSpec, ...]):
    """``(values, make)``: the message's struct input and the message from struct's output.

    Raises
    ------
    ValueError
        An array field together with text or keyword-only fields (not supported).
    """
    names = [s.name for s in specs]
    text = [(i, _text_encoder(cls.NAME, s)) for i, s in enumerate(specs) if s.kind == "str"]
    arrays = [(i, s.count) for i, s in enumerate(specs) if s.kind == "array"]
    keywords = any(s.kw_only for s in specs)
    if arrays and (text or keywords):
        raise ValueError(f"{cls.__name__}: an array field with text or keyword-only fields is not supported")
    values = _field_getter(names)
    if text:
        return _text_codec(cls, names, text, keywords, values)
    if arrays:
        return _array_codec(cls, names, arrays, values)
    return values, _plain_make(cls, names, keywords)


def register(cls: type[M]) -> type[M]:
    """Class decorator: derive the layout of a message dataclass and register it.

    The class must be a ``@dataclass(frozen=True, slots=True)`` subclass of
    :class:`Message` with ``TYPE_ID`` and ``NAME`` set and every field declared
    with :func:`wire`. Checks: the id is new, not reserved, and the payload
    fits :data:`~firmware_protocol.constants.MAX_PAYLOAD`.
    """
    type_id = _check_type_id(cls)
    fmt, specs, payload = _payload_layout(cls)
    cls.DIRECTION = Direction.of_type_id(type_id)
    cls.SIZE = payload.size
    cls.FIELDS = specs
    cls.PAYLOAD_STRUCT = payload
    cls.FRAME_STRUCT = struct.Struct("<BBBBH" + fmt)
    values, make = _codec(cls, specs)
    cls._values = staticmethod(values)
    cls.from_wire_values = staticmethod(make)
    cls.DESCRIPTION = inspect.cleandoc(cls.__doc__ or "")
    cls.__doc__ = cls.DESCRIPTION + "\n\n" + _layout_doc(cls)
    REGISTRY[type_id] = cls
    return cls


def _layout_doc(cls: type[Message]) -> str:
    arrow = "host -> drive" if cls.DIRECTION is Direction.HOST_TO_DRIVE else "drive -> host"
    diagram = "\n".join("    " + line for line in byte_diagram(cls.FIELDS).splitlines())
    table = "\n".join("    " + line for line in layout_table(cls.FIELDS).splitlines())
    return (f"Wire layout: type 0x{cls.TYPE_ID:02X}, {arrow}, payload {cls.SIZE} "
            f"bytes, frame {cls.SIZE + OVERHEAD} bytes (little-endian)::\n\n"
            f"{diagram}\n\n{table}\n")


def message_class(type_id: int) -> type[Message]:
    """Message class registered under ``type_id``.

    Raises
    ------
    UnknownMessageType
        No message of this protocol version has that id.
    """
    try:
        return REGISTRY[type_id]
    except KeyError:
        raise UnknownMessageType(f"no message type 0x{type_id:02X}") from None
