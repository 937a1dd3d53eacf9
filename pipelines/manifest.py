"""Data manifests: which takes make up a dataset, where they are and what they must hash to.

A manifest is a CSV file with the columns take_id, subject, description, path, sha256,
split (train or test) and marker_set. ``path`` is relative to the data root (given on the
command line, or by a ``# data_root: DIR`` line at the top, relative to the manifest) or a
URL (file://, http://, https://), fetched once into a local cache and verified.
"""

from __future__ import annotations

import csv
import io
import re
import shutil
import urllib.parse
import urllib.request
from dataclasses import dataclass
from pathlib import Path

from mocap_core.io.files import atomic_write, file_sha256

COLUMNS = ("take_id", "subject", "description", "path", "sha256", "split", "marker_set")
# take_id and subject name files and folders of the store: one plain path component each.
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,127}$")


class ManifestError(ValueError):
    """A manifest or one of its entries that cannot be used."""


@dataclass(frozen=True)
class Entry:
    take_id: str
    subject: str
    description: str
    path: str
    sha256: str
    split: str
    marker_set: str


@dataclass(frozen=True)
class Manifest:
    path: Path
    name: str
    data_root: Path | None
    entries: tuple[Entry, ...]
    sha256: str

    def split(self, which: str) -> list[Entry]:
        return [e for e in self.entries if e.split == which]


def read_manifest(path: str | Path) -> Manifest:
    path = Path(path)
    if not path.is_file():
        raise ManifestError(f"{path}: no such manifest")
    lines = path.read_text().splitlines()
    data_root = None
    for line in lines:
        if line.startswith("# data_root:"):
            data_root = (path.parent / line.split(":", 1)[1].strip()).resolve()
    rows = list(csv.DictReader(line for line in lines if not line.startswith("#")))
    if not rows:
        raise ManifestError(f"{path}: no entries")
    missing = [c for c in COLUMNS if c not in rows[0]]
    if missing:
        raise ManifestError(f"{path}: missing columns {', '.join(missing)}")
    entries = []
    for number, row in enumerate(rows, 2):
        if row["split"] not in ("train", "test"):
            raise ManifestError(f"{path}: line {number}: split must be train or test, not {row['split']!r}")
        entry = Entry(**{c: (row[c] or "").strip() for c in COLUMNS})
        for column in ("take_id", "subject"):
            value = getattr(entry, column)
            if not _NAME.match(value):
                raise ManifestError(
                    f"{path}: line {number}: {column} {value!r} must be letters, digits, '.', '_' or '-' "
                    "(it names a file in the store)"
                )
        entries.append(entry)
    ids = [e.take_id for e in entries]
    if len(set(ids)) != len(ids):
        raise ManifestError(f"{path}: duplicate take ids")
    return Manifest(path=path, name=path.stem, data_root=data_root, entries=tuple(entries), sha256=file_sha256(path))


def _inside(root: Path, relative: str) -> Path:
    """``root/relative``, refusing absolute paths, '..' and symlinks that leave the root."""
    candidate = Path(relative)
    if candidate.is_absolute() or ".." in candidate.parts:
        raise ManifestError(f"{relative}: paths in a manifest must stay inside the data root")
    target = (root / candidate).resolve()
    if not target.is_relative_to(root.resolve()):
        raise ManifestError(f"{relative}: resolves outside the data root {root}")
    return target


def _fetch(url: str, sha256: str, cache: Path) -> Path:
    target = cache / sha256 / Path(urllib.parse.urlparse(url).path).name
    if target.is_file() and file_sha256(target) == sha256:
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    part = target.with_suffix(target.suffix + ".part")
    with urllib.request.urlopen(url, timeout=60) as response, open(part, "wb") as out:
        shutil.copyfileobj(response, out)
    part.replace(target)
    return target


def resolve_entry(entry: Entry, data_root: Path | None, cache: Path) -> Path:
    """The local file of an entry, checked against its sha256."""
    scheme = urllib.parse.urlparse(entry.path).scheme
    if scheme in ("http", "https", "file"):
        path = _fetch(entry.path, entry.sha256, cache)
    else:
        if data_root is None:
            raise ManifestError(f"{entry.take_id}: no data root for relative path {entry.path}")
        path = _inside(data_root, entry.path)
    if not path.is_file():
        raise ManifestError(f"{entry.take_id}: {path} does not exist")
    actual = file_sha256(path)
    if actual != entry.sha256:
        raise ManifestError(f"{entry.take_id}: {path} has sha256 {actual}, the manifest expects {entry.sha256}")
    return path


def write_manifest(path: str | Path, entries: list[Entry], data_root: str | Path | None = None) -> Path:
    """Write ``entries`` as a manifest (atomically), with an absolute ``data_root`` line."""
    buffer = io.StringIO()
    if data_root is not None:
        buffer.write(f"# data_root: {Path(data_root).resolve()}\n")
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(COLUMNS)
    for entry in entries:
        writer.writerow([getattr(entry, column) for column in COLUMNS])
    text = buffer.getvalue()
    atomic_write(Path(path), lambda tmp: tmp.write_text(text))
    return Path(path)
