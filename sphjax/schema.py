"""The checks every case-file table shares: one value of a kind against its rule, a table of
keys against its schema, and `CaseError`, whose message is one line for the user (the key, the
value, what is allowed). `case` validates the top level and [[blocks]] with them, `probes` its
[[probes]] tables."""
from __future__ import annotations

import difflib
import math


class CaseError(ValueError):
    """A case file or override is invalid: the message is one line for the user."""


POS, NONNEG, ANY = "a positive number", "a number >= 0", "a number"


def describe(kind, allowed) -> str:
    """What a key of this kind and rule accepts, for the message of a bad or missing value."""
    if kind == "bool":
        return "true or false"
    if kind == "str":
        return f"one of {', '.join(map(repr, allowed))}" if allowed else "a string"
    number = (f"a number in [{allowed[0]}, {allowed[1]}]" if isinstance(allowed, tuple)
              else allowed or ANY)
    return f"a list of numbers (each {number})" if kind == "list" else number


def check_value(key, value, kind, allowed):
    """Type- and range-check one value; returns it normalised (int -> float)."""
    shown = repr(value)
    if kind == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise CaseError(f"{key} = {shown}: expected {describe(kind, allowed)}")
        value = float(value)
        if allowed == POS and value <= 0 or allowed == NONNEG and value < 0:
            raise CaseError(f"{key} = {shown}: expected {allowed}")
        if isinstance(allowed, tuple) and not allowed[0] <= value <= allowed[1]:
            raise CaseError(f"{key} = {shown}: expected {describe(kind, allowed)}")
    elif kind == "bool":
        if not isinstance(value, bool):
            raise CaseError(f"{key} = {shown}: expected true or false")
    elif kind == "str":
        # a wrong type names the choices too: the user needs them either way
        if not isinstance(value, str) or allowed and value not in allowed:
            raise CaseError(f"{key} = {shown}: expected {describe(kind, allowed)}")
    elif kind == "list":
        if not isinstance(value, list):
            raise CaseError(f"{key} = {shown}: expected {describe(kind, allowed)}")
        value = [check_value(key, v, "float", allowed) for v in value]
    return value


def suggest(key, known):
    close = difflib.get_close_matches(key, known, n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def check_table(prefix, table, schema) -> dict:
    """One [[blocks]] / [[probes]] table: every key known to `schema` and of its kind."""
    if not isinstance(table, dict):
        raise CaseError(f"{prefix} = {table!r}: expected a table")
    out = {}
    for key, value in table.items():
        if key not in schema:
            raise CaseError(f"{prefix}.{key} = {value!r}: unknown key"
                            f"{suggest(key, schema)}; allowed: {', '.join(schema)}")
        kind, _, allowed = schema[key]
        out[key] = check_value(f"{prefix}.{key}", value, kind, allowed)
    return out
