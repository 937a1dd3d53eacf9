"""Checks of a loaded model's contents: each raises ``ValueError`` with a one-line reason.

A model's checksums catch accidents; these catch contents no training can produce (non-finite
or out-of-range values, shapes that disagree, a covariance that is not positive definite), so a
damaged or edited model is refused instead of filling with garbage. Lengths are in mm.
"""

from __future__ import annotations

from collections.abc import Mapping
from numbers import Integral, Real

import numpy as np

MAX_POSITION_MM = 10_000.0  # 10 m: no body-frame or local marker position is farther out
SYMMETRY_TOLERANCE = 1e-9  # relative to the largest entry


def numeric(name: str, value: object, kinds: str = "biuf") -> np.ndarray:
    """``value`` as an array of one of the dtype ``kinds`` (b bool, i/u integer, f float)."""
    array = np.asarray(value)
    if array.dtype.kind not in kinds:
        raise ValueError(f"{name} has dtype {array.dtype}, expected {_kind_names(kinds)}")
    return array


def _kind_names(kinds: str) -> str:
    names = {"b": "bool", "i": "integer", "u": "integer", "f": "float"}
    return " or ".join(dict.fromkeys(names[k] for k in kinds))


def shaped(name: str, array: np.ndarray, shape: tuple[int | None, ...]) -> np.ndarray:
    """Check ``array``'s shape; None in ``shape`` matches any length."""
    ok = array.ndim == len(shape) and all(
        want is None or got == want for got, want in zip(array.shape, shape, strict=False)
    )
    if not ok:
        want = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"{name} is shaped {array.shape}, expected {want}")
    return array


def finite(name: str, array: np.ndarray, limit: float | None = None) -> np.ndarray:
    """Every value finite and, if ``limit`` is given, within +-limit."""
    if not np.isfinite(array).all():
        raise ValueError(f"{name} holds non-finite values")
    if limit is not None and array.size and np.abs(array).max() > limit:
        raise ValueError(f"{name} holds values beyond {limit:g} (largest {np.abs(array).max():.3g})")
    return array


def positions(name: str, array: np.ndarray, allow_nan: bool = False) -> np.ndarray:
    """Marker positions or offsets: finite (NaN allowed where ``allow_nan``) and within 10 m."""
    known = array[~np.isnan(array)] if allow_nan else array
    return finite(name, known, MAX_POSITION_MM) if known.size else known


def indices(name: str, array: np.ndarray, low: int, high: int) -> np.ndarray:
    """Integer values in [low, high)."""
    array = numeric(name, array, "iu").astype(np.int64)
    if array.size and (array.min() < low or array.max() >= high):
        raise ValueError(f"{name} holds values outside [{low}, {high})")
    return array


def covariance(name: str, matrix: np.ndarray, floor: float) -> np.ndarray:
    """A symmetric covariance whose smallest eigenvalue is at least ``floor``."""
    finite(name, matrix)
    scale = max(float(np.abs(matrix).max()), 1.0)
    if np.abs(matrix - matrix.T).max() > SYMMETRY_TOLERANCE * scale:
        raise ValueError(f"{name} is not symmetric")
    try:  # a Cholesky factor exists iff every eigenvalue exceeds the floor; cheaper than eigenvalues
        np.linalg.cholesky(matrix - floor * np.eye(len(matrix)))
    except np.linalg.LinAlgError:
        smallest = float(np.linalg.eigvalsh(matrix)[0])
        raise ValueError(
            f"{name} is not positive definite (smallest eigenvalue {smallest:.3g}, at least {floor:g})"
        ) from None
    return matrix


def in_range(
    owner: str, params: Mapping[str, object], key: str, low: float, high: float, integer: bool = False
) -> None:
    """``params[key]`` a number (an integer if ``integer``) in [low, high]."""
    value = params[key]
    kind = Integral if integer else Real
    if isinstance(value, bool) or not isinstance(value, kind) or not low <= value <= high:
        what = "an integer" if integer else "a number"
        raise ValueError(f"{owner}: {key}={value!r} must be {what} in [{low:g}, {high:g}]")


def open_range(owner: str, params: Mapping[str, object], key: str, low: float, high: float) -> None:
    """``params[key]`` a number in (low, high]."""
    value = params[key]
    if isinstance(value, bool) or not isinstance(value, Real) or not low < value <= high:
        raise ValueError(f"{owner}: {key}={value!r} must be a number in ({low:g}, {high:g}]")
