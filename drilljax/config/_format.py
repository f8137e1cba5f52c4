"""How configuration values are written: as TOML scalars and in refusal messages.

A value appears in a message the way a user would write it in the file
(``_toml_value``), so an error message can be copied back into a config.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping


def _fmt(x) -> str:
    """A number for messages: integers without a decimal point, floats by repr."""
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, numbers.Integral):
        return str(int(x))
    x = float(x)
    if x.is_integer() and abs(x) < 1e16:
        return str(int(x))
    return repr(x)


def _floor_sig(x: float, digits: int = 3) -> str:
    """x rounded *down* to ``digits`` significant digits, so the printed limit is accepted."""
    if x <= 0 or not math.isfinite(x):
        return _fmt(x)
    exponent = math.floor(math.log10(x)) - (digits - 1)
    scaled = math.floor(x / 10.0**exponent)
    value = scaled * 10.0**exponent
    if value > x:  # round-off in the power of ten
        value = (scaled - 1) * 10.0**exponent
    return f"{value:.{digits}g}"


def _ceil_sig(x: float, digits: int = 3) -> str:
    """x rounded *up* to ``digits`` significant digits, so the printed lower limit is accepted."""
    if x <= 0 or not math.isfinite(x):
        return _fmt(x)
    exponent = math.floor(math.log10(x)) - (digits - 1)
    scaled = math.ceil(x / 10.0**exponent - 1e-9)  # 2e-9 stays 2e-9, not 2.01e-9, despite round-off
    text = f"{scaled * 10.0**exponent:.{digits}g}"
    if float(text) < x:  # as read back, the printed limit must hold
        text = f"{(scaled + 1) * 10.0**exponent:.{digits}g}"
    return text


def _toml_string(text: str) -> str:
    out = ['"']
    for ch in text:
        if ch == '"':
            out.append('\\"')
        elif ch == "\\":
            out.append("\\\\")
        elif ch == "\n":
            out.append("\\n")
        elif ch == "\t":
            out.append("\\t")
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04X}")
        else:
            out.append(ch)
    out.append('"')
    return "".join(out)


def _toml_value(value) -> str:
    """A scalar as TOML (also used in messages, so users see what they would write)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)  # shortest repr round-trips exactly and is valid TOML
    if isinstance(value, str):
        return _toml_string(value)
    return repr(value)


def _type_name(value) -> str:
    if isinstance(value, bool):
        return "boolean"
    if isinstance(value, numbers.Integral):
        return "integer"
    if isinstance(value, numbers.Real):
        return "float"
    if isinstance(value, str):
        return "string"
    if isinstance(value, Mapping):
        return "table"
    if isinstance(value, (list, tuple)):
        return "array"
    return type(value).__name__


def _brief(value, limit: int = 80) -> str:
    """``_toml_value(value)`` for a message: cut to ``limit`` characters with the full length named (a 50 MB
    string in a config must not come back on stderr whole)."""
    text = _toml_value(value)
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} characters)"


def _show(value) -> str:
    return f"{_type_name(value)} {_brief(value)}"
