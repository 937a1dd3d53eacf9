"""File primitives every writer shares: atomic replacement, content hashing and strict JSON."""

from __future__ import annotations

import hashlib
import json
import math
import numbers
import os
import tempfile
from collections.abc import Callable
from pathlib import Path


def file_sha256(path: str | Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write(target: str | Path, write: Callable[[Path], object]) -> None:
    """Call ``write(temporary_path)`` then rename into place, so no partial file is ever seen.

    The file gets the mode an ordinary ``open`` would give it (0666 less the umask), not the
    0600 of a temporary file, so a shared model or output stays readable by the group.
    """
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    # The temporary name ends like the target: ezc3d appends ".c3d" to names that do not.
    handle, tmp = tempfile.mkstemp(prefix=f".{target.stem}.", suffix=f".part{target.suffix.lower()}", dir=target.parent)
    os.close(handle)
    try:
        write(Path(tmp))
        os.chmod(tmp, 0o666 & ~_current_umask())
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def strict_json(data: object) -> object:
    """``data`` with every non-finite float (NaN, inf, numpy's too) as None and numpy scalars as
    Python ones, so that the text is JSON by the standard, which has no NaN."""
    if type(data).__module__ == "numpy" and hasattr(data, "tolist"):
        data = data.tolist()  # numpy scalars and arrays as Python values
    if isinstance(data, dict):
        return {str(key): strict_json(value) for key, value in data.items()}
    if isinstance(data, list | tuple):
        return [strict_json(value) for value in data]
    if isinstance(data, bool | str) or data is None:
        return data
    if isinstance(data, numbers.Integral):
        return int(data)
    if isinstance(data, numbers.Real):
        value = float(data)
        return value if math.isfinite(value) else None
    return data


def json_text(data: object, indent: int | None = 1) -> str:
    """Strict JSON text of ``data`` (non-finite numbers become null; anything else that JSON
    cannot hold raises)."""
    return json.dumps(strict_json(data), indent=indent, allow_nan=False)


def write_json(target: str | Path, data: object, indent: int | None = 1) -> None:
    """Write ``data`` as strict JSON, atomically."""
    text = json_text(data, indent)
    atomic_write(target, lambda tmp: tmp.write_text(text))
