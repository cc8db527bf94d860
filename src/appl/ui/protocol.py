"""The browser interface's message protocol: what a page may send, checked before anything acts on it.

Every message from a page is one JSON object {"type": T, ...fields} in a text frame of at most `MAX_BYTES`.
`SCHEMAS` declares, per type, each field's kind and range; a message with an unknown type, a missing, extra,
mistyped or out-of-range field, or over the connection's rate (`RateLimiter`) is refused with a one-line
`ProtocolError` that the server sends back to the page (shown there) instead of acting on it.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass

from appl.errors import ApplError
from appl.robot.jackal import JackalConfig

MAX_BYTES = 4096  # a text frame larger than this is refused unread
_JACKAL = JackalConfig()


class ProtocolError(ApplError):
    """A message from a page that the server refuses (the message names the field and the rule)."""


@dataclass(frozen=True)
class Field:
    """One field of a message: kind "num" (a finite number in [low, high]), "int" (an integer in [low, high]),
    "str" (at most `high` characters), "choice" (one of `choices`) or "bool"."""

    kind: str
    low: float = -math.inf
    high: float = math.inf
    choices: tuple = ()
    optional: bool = False


#: message type -> its fields. The drive limits are the Jackal's (robot.jackal.JackalConfig max_v, max_w).
SCHEMAS: dict[str, dict[str, Field]] = {
    "drive": {"v": Field("num", -_JACKAL.max_v, _JACKAL.max_v), "w": Field("num", -_JACKAL.max_w, _JACKAL.max_w),
              "seq": Field("int", 0, 2**53, optional=True)},
    "pause": {"paused": Field("bool")},
    "speed": {"value": Field("num", 0.5, 4.0)},
    "world": {"spec": Field("str", high=300)},
    "start": {"mode": Field("choice", choices=("auto", "drive"))},
    "stop": {},
    "takeover": {"kind": Field("choice", choices=("A", "B")), "rewind": Field("num", 0.0, 5.0, optional=True)},
    "rewind": {"seconds": Field("num", 0.0, 5.0)},
    "handback": {},
    "feedback": {"value": Field("int", -1, 1)},
    "score": {"value": Field("num", -1.0, 1.0)},
    "learn": {"learner": Field("str", high=40), "budget": Field("str", high=40, optional=True)},
    "cancel": {},
    "deploy": {"path": Field("str", high=400, optional=True)},
    "ping": {"id": Field("int", 0, 2**53)},
}


def _check_field(mtype: str, name: str, f: Field, value) -> None:
    where = f"{mtype}.{name}"
    if f.kind == "bool":
        if not isinstance(value, bool):
            raise ProtocolError(f"{where} must be true or false, got {value!r}")
    elif f.kind in ("num", "int"):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ProtocolError(f"{where} must be a number, got {type(value).__name__}")
        if not math.isfinite(value):
            raise ProtocolError(f"{where} must be finite")
        if f.kind == "int" and value != int(value):
            raise ProtocolError(f"{where} must be an integer, got {value}")
        if not f.low <= value <= f.high:
            raise ProtocolError(f"{where} = {value:g} is out of range [{f.low:g}, {f.high:g}]")
    elif f.kind == "str":
        if not isinstance(value, str):
            raise ProtocolError(f"{where} must be a string, got {type(value).__name__}")
        if len(value) > f.high:
            raise ProtocolError(f"{where} is too long ({len(value)} > {int(f.high)} characters)")
    elif f.kind == "choice":
        if value not in f.choices:
            raise ProtocolError(f"{where} must be one of {', '.join(map(str, f.choices))}, got {value!r}")


def parse_message(text: str | bytes | None) -> dict:
    """The checked message of one WebSocket frame, or ProtocolError naming what is wrong with it."""
    if text is None:
        raise ProtocolError("binary frames are not accepted; send JSON text")
    if isinstance(text, bytes):
        raise ProtocolError("binary frames are not accepted; send JSON text")
    if len(text) > MAX_BYTES:  # characters >= bytes / 4: a cheap bound first, the exact one below
        raise ProtocolError(f"message too large ({len(text)} characters > {MAX_BYTES} bytes)")
    if len(text.encode()) > MAX_BYTES:
        raise ProtocolError(f"message too large (> {MAX_BYTES} bytes)")
    try:
        msg = json.loads(text)
    except (json.JSONDecodeError, RecursionError):
        raise ProtocolError("message is not valid JSON") from None
    if not isinstance(msg, dict):
        raise ProtocolError(f"message must be a JSON object, got {type(msg).__name__}")
    mtype = msg.get("type")
    if not isinstance(mtype, str) or mtype not in SCHEMAS:
        raise ProtocolError(f"unknown message type {str(mtype)[:40]!r}; known: {', '.join(SCHEMAS)}")
    schema = SCHEMAS[mtype]
    extra = sorted(set(msg) - set(schema) - {"type"})
    if extra:
        raise ProtocolError(f"{mtype}: unknown field {str(extra[0])[:40]!r}; fields: {', '.join(schema) or 'none'}")
    for name, f in schema.items():
        if name not in msg:
            if f.optional:
                continue
            raise ProtocolError(f"{mtype}: missing field {name!r}")
        _check_field(mtype, name, f, msg[name])
    return msg


class RateLimiter:
    """A token bucket per connection: `rate` messages per second on average, bursts of `burst`.

    rate: sustained messages per second. burst: the bucket's size. clock: the time source (tests pass their own)."""

    def __init__(self, rate: float = 60.0, burst: float = 120.0, clock=time.monotonic):
        self.rate, self.burst, self.clock = rate, burst, clock
        self.tokens = burst
        self.last = clock()

    def allow(self) -> bool:
        now = self.clock()
        self.tokens = min(self.burst, self.tokens + (now - self.last) * self.rate)
        self.last = now
        if self.tokens >= 1.0:
            self.tokens -= 1.0
            return True
        return False
