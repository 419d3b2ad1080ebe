"""The field rules every frozen configuration of snmap shares (the method's, the simulator's and
the run layer's): a range check, and ``NAME=VALUE`` strings parsed as a field's type. Each error
is one line naming the field and what it allows.
"""

from __future__ import annotations

import math

__all__ = ["check_range", "parse_value", "split_assignment"]


def check_range(name: str, value, lo, hi, *, lo_open: bool = False):
    """Refuse ``value`` outside [lo, hi] (or (lo, hi]) or NaN, in one line naming the field."""
    ok = (value > lo if lo_open else value >= lo) and value <= hi
    if not ok or (isinstance(value, float) and math.isnan(value)):
        left = "(" if lo_open else "["
        raise ValueError(f"{name} must be in {left}{lo}, {hi}]; got {value!r}")


def split_assignment(item: str, what: str, form: str = "NAME=VALUE") -> tuple[str, str]:
    """``"name=value"`` -> (name, value text); ``what`` names the flag and ``form`` the
    expected shape in the error."""
    name, sep, text = str(item).partition("=")
    name = name.strip()
    if not sep or not name:
        raise ValueError(f"{what} expects {form}; got {item!r}")
    return name, text.strip()


def parse_value(name: str, text, kind):
    """``text`` (a string, or an already typed value from a JSON file) as a value of ``kind``
    (bool, int, float or str). Booleans are true/false/1/0; a float field takes any number and
    holds a float; an int field refuses a fraction."""
    if kind in (bool, "bool"):
        if isinstance(text, bool):
            return text
        if str(text).lower() in ("true", "false", "1", "0"):
            return str(text).lower() in ("true", "1")
        raise ValueError(f"{name} must be true or false; got {text!r}")
    if kind in (float, "float"):
        if isinstance(text, bool):
            raise ValueError(f"{name} must be a number; got {text!r}")
        try:
            return float(text)
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be a number; got {text!r}") from None
    if kind in (int, "int"):
        if isinstance(text, bool):
            raise ValueError(f"{name} must be an integer; got {text!r}")
        try:
            v = float(text)
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be an integer; got {text!r}") from None
        if not math.isfinite(v) or v != int(v):
            raise ValueError(f"{name} must be an integer; got {text!r}")
        return int(v)
    if kind in (str, "str"):
        return str(text)
    raise ValueError(f"{name}: a field of type {kind!r} cannot be set from text")
