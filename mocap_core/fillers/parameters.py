"""The one parameter channel: KEY=VALUE text, integer and name lists parsed once, and settings
checked and typed against an estimator's ``get_params`` defaults.

Every face (CLI ``train``/``fill``/``evaluate``, the bulk flow, ``schedule``, the pyfunc
model) passes its settings through ``coerce_params``, so an unknown key or a value of the
wrong type fails the same way everywhere, naming the method and the keys it accepts.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

_TRUE = {"true", "1", "yes", "on"}
_FALSE = {"false", "0", "no", "off"}


def parse_assignments(items: Iterable[str], option: str = "--param") -> dict[str, str]:
    """``["a=1", "b=x"]`` -> ``{"a": "1", "b": "x"}``; a key given twice is an error."""
    out: dict[str, str] = {}
    for item in items:
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ValueError(f"{option} {item!r}: expected KEY=VALUE")
        if key in out:
            raise ValueError(f"{option}: {key!r} given twice")
        out[key] = value.strip()
    return out


def parse_int_list(text: str) -> list[int]:
    try:
        return [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ValueError(f"{text!r} is not a comma-separated list of integers") from None


def parse_name_list(text: str) -> tuple[str, ...]:
    """``"a, b,c"`` -> ``("a", "b", "c")``."""
    return tuple(name.strip() for name in text.split(",") if name.strip())


def _coerce(owner: str, key: str, default: object, value: object) -> object:
    what = f"{owner}: {key}={value!r}"
    if isinstance(default, tuple):  # names, as text "a,b" or a JSON list; the filler checks them
        if isinstance(value, str):
            value = parse_name_list(value)
        if isinstance(value, list | tuple) and value and all(isinstance(v, str) and v.strip() for v in value):
            return tuple(v.strip() for v in value)
        raise ValueError(f"{what}: expected comma-separated names")
    if isinstance(default, str):  # a named choice; the filler checks it
        if isinstance(value, str) and value.strip():
            return value.strip()
        raise ValueError(f"{what}: expected a name")
    if isinstance(value, str):
        text = value.strip().lower()
        if text in ("none", "null", ""):
            if default is None:
                return None
            raise ValueError(f"{what}: needs a value")
        if isinstance(default, bool):
            if text in _TRUE | _FALSE:
                return text in _TRUE
            raise ValueError(f"{what}: expected true or false")
        try:
            if isinstance(default, int):
                return int(text)
            return float(text)
        except ValueError:
            kind = "an integer" if isinstance(default, int) else "a number"
            raise ValueError(f"{what}: expected {kind}") from None
    if value is None:
        if default is None:
            return None
        raise ValueError(f"{what}: needs a value")
    if isinstance(default, bool) or isinstance(value, bool):
        if isinstance(default, bool) and isinstance(value, bool):
            return value
        raise ValueError(f"{what}: expected {'true or false' if isinstance(default, bool) else 'a number'}")
    if isinstance(default, int) and isinstance(value, int):
        return value
    if isinstance(default, int) and isinstance(value, float) and value.is_integer():
        return int(value)
    if not isinstance(default, int) and isinstance(value, int | float):
        return float(value)
    raise ValueError(f"{what}: expected {'an integer' if isinstance(default, int) else 'a number'}")


def coerce_params(owner: str, defaults: Mapping[str, object], given: Mapping[str, object]) -> dict[str, object]:
    """``given`` (text or JSON values) typed like ``defaults``; unknown keys are refused."""
    unknown = sorted(set(given) - set(defaults))
    if unknown:
        raise ValueError(
            f"{owner}: unknown setting(s) {', '.join(unknown)}; accepted: {', '.join(sorted(defaults)) or 'none'}"
        )
    return {key: _coerce(owner, key, defaults[key], value) for key, value in given.items()}
