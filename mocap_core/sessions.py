"""Sessions: the takes a lab records of one subject in one folder, used as each other's subject takes.

Rules, the same for ``mocap-fill fill`` and the bulk flow:

- A take's subject is its C3D's ``SUBJECTS:NAMES``, else its labels' subject prefix (``Male:LFHD``).
  A file naming two or more subjects, or none, has no session subject.
- The session of a take is the other takes given to the same command in the same folder with the
  same subject. A take with no subject information is filled alone (no session), with one
  exception: a static trial (below) without subject information in a folder whose takes name
  exactly one subject joins that subject's session, since a lab's static trial is often saved
  without a subject name. Folders are never pooled across subjects: another subject's placement
  is worse than the training placement.
- A static trial is a take whose file name contains "static" or "cal" (any case), or whose
  markers move almost not at all (``is_still``).
"""

from __future__ import annotations

import re
from collections import defaultdict
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

STATIC_NAME = re.compile(r"static|cal", re.IGNORECASE)
STILL_MM = 25.0  # a static trial's markers stay within this RMS distance of where they stand (median marker)


@dataclass(frozen=True)
class TakeFacts:
    """What grouping needs of one input: its path and the subjects the file names."""

    path: Path
    subjects: tuple[str, ...] = ()

    @property
    def subject(self) -> str | None:
        return self.subjects[0] if len(self.subjects) == 1 else None


def named_static(path: str | Path) -> bool:
    """The file name says static trial ("static" or "cal" in it, any case)."""
    return bool(STATIC_NAME.search(Path(path).stem))


def is_still(positions: np.ndarray) -> bool:
    """(frames, markers, 3), NaN where missing: do the markers hardly move (a static trial)?"""
    seen = np.isfinite(positions).all(axis=2)
    shown = seen.sum(axis=0) >= 2
    if not shown.any():
        return False
    with np.errstate(invalid="ignore"):
        centre = np.nanmean(positions[:, shown], axis=0)
        rms = np.sqrt(np.nanmean(((positions[:, shown] - centre) ** 2).sum(axis=2), axis=0))
    return bool(np.median(rms) < STILL_MM)


def group_sessions(facts: Sequence[TakeFacts], still: Callable[[Path], bool] | None = None) -> dict[Path, list[Path]]:
    """{input path: the other inputs of its session, in the given order} (empty: filled alone).
    ``still(path)`` says whether a take without subject information is a static trial by its
    movement; it is only asked of such takes in a folder with exactly one named subject."""
    by_key: dict[tuple[Path, str], list[Path]] = defaultdict(list)
    folder_subjects: dict[Path, set[str]] = defaultdict(set)
    for fact in facts:
        if fact.subject is not None:
            folder_subjects[fact.path.parent].add(fact.subject)
    for fact in facts:
        folder, subject = fact.path.parent, fact.subject
        if subject is None and not fact.subjects and len(folder_subjects[folder]) == 1:
            if named_static(fact.path) or (still is not None and still(fact.path)):
                subject = next(iter(folder_subjects[folder]))
        if subject is not None:
            by_key[(folder, subject)].append(fact.path)
    out: dict[Path, list[Path]] = {fact.path: [] for fact in facts}
    for members in by_key.values():
        for path in members:
            out[path] = [other for other in members if other != path]
    return out


def static_trial(path: Path, positions: np.ndarray) -> bool:
    """The documented rule: by name, or by (lack of) movement."""
    return named_static(path) or is_still(positions)


class SessionTakes:
    """The sessions of one command's inputs, each session take read once (in a child) and kept
    for every take of its session. A session take that cannot be read, or is of another marker
    set than the model's, is skipped for the session, and the fill of every take goes on."""

    def __init__(self, inputs: Sequence[str | Path], marker_set) -> None:
        self.marker_set = marker_set
        self._read: dict[Path, object] = {}  # path: Take, or the one line why it cannot be used
        self.mates = group_sessions(input_facts(inputs), still=self._still)

    def _take(self, path: Path):
        if path not in self._read:
            self._read[path] = read_session_take(path, self.marker_set)
        return self._read[path]

    def _still(self, path: Path) -> bool:
        take = self._take(path)
        return not isinstance(take, str) and is_still(take.positions)

    def for_take(self, path: str | Path) -> tuple[list, dict | None]:
        """The session's other takes usable for ``path`` and what ``fill.json`` records of them
        (None: the take is alone in its session)."""
        return session_takes(self.mates.get(Path(path), []), self._take)


def read_session_take(path: Path, marker_set):
    """A session take read in a child as ``marker_set``, or the one line why it cannot be used."""
    from mocap_core.io.isolated import marker_labels_isolated, read_take_isolated
    from mocap_core.take import model_mismatch

    try:
        take = read_take_isolated(path, marker_set)
        reason = model_mismatch(take, marker_labels_isolated(path))
        if reason is None and not take.observed.any():
            reason = "no marker is observed in any frame"
        return take if reason is None else f"{path}: {reason}"
    except Exception as exc:  # one bad session take never stops a fill
        text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        return text if str(path) in text else f"{path}: {text}"


def session_takes(mates: Sequence[Path], read: Callable[[Path], object]) -> tuple[list, dict | None]:
    """The takes of ``mates`` that ``read`` gives (it returns a Take or a reason) and the record
    of them for ``fill.json``: used takes (path, sha256, static) and skipped ones (None: no mates)."""
    if not mates:
        return [], None
    takes, used, skipped = [], [], []
    for mate in mates:
        take = read(Path(mate))
        if isinstance(take, str):
            skipped.append(f"session take skipped: {take}")
            continue
        takes.append(take)
        used.append({"path": str(mate), "sha256": take.sha256, "static": static_trial(Path(mate), take.positions)})
    return takes, {"takes": used, "skipped": skipped}


def input_facts(inputs: Sequence[str | Path]) -> list[TakeFacts]:
    """Each input's subjects as the file names them (read in a child); an unreadable file gets
    an ambiguous answer, so it joins no session (its own fill reports what is wrong with it)."""
    from mocap_core.io.c3d import subject_names
    from mocap_core.io.isolated import DEFAULT_MEMORY_CAP, DEFAULT_TIMEOUT_S, run_isolated

    facts = []
    for path in map(Path, inputs):
        try:
            names = tuple(run_isolated(subject_names, (path,), path, DEFAULT_TIMEOUT_S, DEFAULT_MEMORY_CAP))
        except Exception:
            names = ("?", "?")
        facts.append(TakeFacts(path, names))
    return facts
