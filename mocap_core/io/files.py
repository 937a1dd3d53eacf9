"""File primitives every writer shares: atomic replacement and content hashing."""

from __future__ import annotations

import hashlib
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
