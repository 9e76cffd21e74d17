"""Rewrite a frame log record by record (for tests that feed ``rasidctl identify --from`` a hostile one)."""

from __future__ import annotations

from pathlib import Path

from firmware_protocol import encode_frame
from rasidctl.runtime.framelog import MAGIC, FrameLogReader
from rasidctl.runtime.records import HEAD as _HEAD, parse_frames
from rasidctl.runtime.records import _LEN, _T  # the record layout (docs/recording.md)


def _frames(frames) -> bytes:
    return b"".join(_LEN.pack(len(e)) + e for e in (encode_frame(f.message, f.seq) for f in frames))


def rewrite(src: Path, dst: Path, edit) -> Path:
    """Copy the frame log ``src`` to ``dst`` with ``edit(kind, frames, written) -> (frames, written)``
    applied to each record's frames (``written``: a write record's count of frames that left whole,
    else ``None``); returning ``None`` drops the record."""
    raw = src.read_bytes()
    header_end = len(MAGIC) + raw[len(MAGIC):].index(b"\n") + 1
    out = [raw[:header_end]]
    with FrameLogReader(src) as log:
        for kind, payload in log.records():
            if kind in ("A", "S"):
                frames, written = parse_frames(payload, kind), None
                body = lambda fs, w: _frames(fs)  # noqa: E731
            elif kind == "R":
                (t_rx,), rest = _T.unpack_from(payload), payload[_T.size:]
                frames, written = parse_frames(rest, kind), None
                body = lambda fs, w, t=t_rx: _T.pack(t) + _frames(fs)  # noqa: E731
            elif kind in ("P", "L"):
                frames, written = parse_frames(payload[1:], kind), payload[0]
                body = lambda fs, w: bytes([w]) + _frames(fs)  # noqa: E731
            else:
                out.append(_HEAD.pack(kind.encode(), len(payload)) + payload)
                continue
            edited = edit(kind, frames, written)
            if edited is None:
                continue
            payload = body(*edited)
            out.append(_HEAD.pack(kind.encode(), len(payload)) + payload)
    dst.write_bytes(b"".join(out))
    return dst
