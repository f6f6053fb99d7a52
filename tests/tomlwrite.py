"""A tiny TOML writer for tests: any dict of TOML values back to text that tomllib reads.

Tables become [sections], lists of tables [[sections]], everything else inline; every key
is quoted, so any string (empty, dotted, control characters) is a valid key. NaN and inf
are written as TOML's nan/inf. Integers must fit TOML's 64 bits.
"""

from __future__ import annotations

import math
from typing import Any

__all__ = ["dumps"]


def _string(text: str) -> str:
    """A TOML basic string: quotes, backslashes and control characters escaped."""
    out = []
    for c in text:
        if c in '"\\':
            out.append("\\" + c)
        elif ord(c) < 0x20 or ord(c) == 0x7F:
            out.append(f"\\u{ord(c):04x}")
        else:
            out.append(c)
    return '"' + "".join(out) + '"'


def _key(k: str) -> str:
    return _string(k)


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        if not -(2**63) <= v < 2**63:
            raise ValueError(f"{v} does not fit a TOML integer")
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"no TOML form for {type(v).__name__}")


def _is_table_array(v: Any) -> bool:
    return isinstance(v, list) and len(v) > 0 and all(isinstance(x, dict) for x in v)


def _table(lines: list[str], path: list[str], table: dict[str, Any]) -> None:
    for k, v in table.items():
        if not isinstance(v, dict) and not _is_table_array(v):
            lines.append(f"{_key(k)} = {_value(v)}")
    for k, v in table.items():
        if isinstance(v, dict):
            lines.append("[" + ".".join(_key(p) for p in [*path, k]) + "]")
            _table(lines, [*path, k], v)
        elif _is_table_array(v):
            for item in v:
                lines.append("[[" + ".".join(_key(p) for p in [*path, k]) + "]]")
                _table(lines, [*path, k], item)


def dumps(doc: dict[str, Any]) -> str:
    lines: list[str] = []
    _table(lines, [], doc)
    return "\n".join(lines) + "\n"
