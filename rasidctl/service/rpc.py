"""The service API's wire format: newline-delimited JSON-RPC 2.0 (``docs/api.md``).

One request per line (UTF-8 JSON, at most :data:`MAX_LINE_BYTES`), one
response per request line, in order; notifications from the service
(``telemetry``, ``event``) are lines too, without an ``id``. Every
malformed input gets a JSON-RPC error object naming the problem, never an
exception: garbage bytes and invalid JSON (-32700), a line that is not a
request (-32600), an unknown method (-32601), bad parameters (-32602).
Batches are not supported (refused with -32600).
"""

from __future__ import annotations

import json
from typing import Any

from rasidctl.output.plain import strict_json

#: The API's version (``status``'s ``api``): major.minor; a minor adds, a major breaks.
API_VERSION = "1.2"
#: Longest request line [bytes, with its newline].
MAX_LINE_BYTES = 64 * 1024
#: Longest method name [characters].
MAX_METHOD_CHARS = 64

PARSE_ERROR = -32700
INVALID_REQUEST = -32600
METHOD_NOT_FOUND = -32601
INVALID_PARAMS = -32602
INTERNAL_ERROR = -32603
#: The service's own errors (JSON-RPC leaves -32000 … -32099 to the server).
REFUSED = -32000          # not now: a job runs, the queue is full, reload during a job
FAULT_LATCHED = -32001    # a trip or a drive fault latched: clear_fault first
NO_DRIVE = -32002         # the drive is not connected
NOT_FOUND = -32003        # no such job


class RpcError(Exception):
    """An error response: ``code``, one-line ``message``, optional ``data``."""

    def __init__(self, code: int, message: str, data: Any = None) -> None:
        super().__init__(message)
        self.code = code
        self.message = message
        self.data = data


def _refuse_constant(name: str) -> float:
    """JSON has no NaN or Infinity (Python's decoder would take them)."""
    raise ValueError(f"not a finite number: {name}")


def parse_request(line: bytes) -> tuple[Any, str, dict, bool]:
    """``(id, method, params, answer)`` of one request line; ``answer`` is false
    for a notification (no ``id`` member), which JSON-RPC says is not answered.

    Raises
    ------
    RpcError
        With the id if it could be read (else ``None``), as JSON-RPC says.
    """
    try:
        text = line.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise RpcError(PARSE_ERROR, f"parse error: not UTF-8 (byte {exc.start})") from None
    try:
        request = json.loads(text, parse_constant=_refuse_constant)
    except (ValueError, RecursionError) as exc:
        raise RpcError(PARSE_ERROR, f"parse error: {str(exc)[:120]}") from None
    if isinstance(request, list):
        raise RpcError(INVALID_REQUEST, "invalid request: batches are not supported")
    if not isinstance(request, dict):
        raise RpcError(INVALID_REQUEST, "invalid request: expected a JSON object")
    rid = request.get("id")
    if rid is not None and (isinstance(rid, bool) or not isinstance(rid, (int, str))
                            or (isinstance(rid, str) and len(rid) > 128)
                            or (isinstance(rid, int) and abs(rid) > 2 ** 53)):
        raise RpcError(INVALID_REQUEST, "invalid request: id must be a number, a string of at most 128 "
                                        "characters, or null")
    if request.get("jsonrpc") != "2.0":
        raise _with_id(RpcError(INVALID_REQUEST, 'invalid request: "jsonrpc" must be "2.0"'), rid)
    method = request.get("method")
    if not isinstance(method, str) or not method or len(method) > MAX_METHOD_CHARS:
        raise _with_id(RpcError(INVALID_REQUEST, "invalid request: method must be a short string"), rid)
    params = request.get("params", {})
    if params is None:
        params = {}
    if not isinstance(params, dict):
        raise _with_id(RpcError(INVALID_PARAMS, "invalid params: expected an object (by-name parameters)"), rid)
    unknown = set(request) - {"jsonrpc", "id", "method", "params"}
    if unknown:
        raise _with_id(RpcError(INVALID_REQUEST, f"invalid request: unknown member {sorted(unknown)[0][:40]!r}"), rid)
    return rid, method, params, "id" in request


def _with_id(error: RpcError, rid: Any) -> RpcError:
    error.id = rid
    return error


def response(rid: Any, result: Any) -> bytes:
    return encode({"jsonrpc": "2.0", "id": rid, "result": result})


def error_response(rid: Any, error: RpcError) -> bytes:
    body = {"code": error.code, "message": error.message}
    if error.data is not None:
        body["data"] = error.data
    return encode({"jsonrpc": "2.0", "id": rid, "error": body})


def notification(method: str, params: Any) -> bytes:
    return encode({"jsonrpc": "2.0", "method": method, "params": params})


def encode(message: dict) -> bytes:
    """One line of strict JSON (non-finite floats as ``null``: :func:`rasidctl.output.plain.strict_json`)."""
    return strict_json(message).encode() + b"\n"


# ------------------------------------------------------------ parameters

def take(params: dict, allowed: dict) -> dict:
    """Check ``params`` against ``allowed`` = ``{name: (types, default)}``; unknown
    names and wrong types are -32602 naming the parameter."""
    unknown = set(params) - set(allowed)
    if unknown:
        name = sorted(map(str, unknown))[0][:40]
        raise RpcError(INVALID_PARAMS, f"invalid params: unknown parameter {name!r} "
                                       f"(known: {', '.join(allowed) or 'none'})")
    out = {}
    for name, (types, default) in allowed.items():
        value = params.get(name, default)
        if value is not None and (isinstance(value, bool) and bool not in types or not isinstance(value, types)):
            names = " or ".join(t.__name__ for t in types)
            raise RpcError(INVALID_PARAMS, f"invalid params: {name} must be {names}, got {type(value).__name__}")
        out[name] = value
    return out
