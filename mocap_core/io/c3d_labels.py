"""Matching a file's point labels to a marker set: by name after the subject prefix, ignoring
case (``lfhd`` is LFHD), and never silently across two subjects (``Alice:*`` and ``Bob:*``)."""

from __future__ import annotations

from mocap_core.markerset import MarkerSet, canonical_label


def subject_prefix(raw: str) -> str:
    """``Alice:LFHD`` -> ``Alice``; ``LFHD`` -> ``""``."""
    raw = raw.strip()
    return raw.rsplit(":", 1)[0].strip() if ":" in raw else ""


def subjects_of(raw_labels: list[str], marker_set: MarkerSet) -> list[str]:
    """The distinct non-empty subject prefixes of the points that match the marker set."""
    wanted = {label.casefold() for label in marker_set.labels}
    found: list[str] = []
    for raw in raw_labels:
        prefix = subject_prefix(raw)
        if prefix and canonical_label(raw).casefold() in wanted and prefix not in found:
            found.append(prefix)
    return found


def match_points(raw_labels: list[str], marker_set: MarkerSet, subject: str | None = None) -> dict[int, int]:
    """{marker set column: index of the file's point} for the markers the file has.

    An exact label wins over one that differs only in case; the first of duplicates wins.
    With ``subject``, only points with that prefix (or with none) are considered.
    """
    exact: dict[str, int] = {}
    folded: dict[str, int] = {}
    for index, raw in enumerate(raw_labels):
        if subject is not None and subject_prefix(raw) not in (subject, ""):
            continue
        label = canonical_label(raw)
        exact.setdefault(label, index)
        folded.setdefault(label.casefold(), index)
    out: dict[int, int] = {}
    for column, label in enumerate(marker_set.labels):
        index = exact.get(label, folded.get(label.casefold()))
        if index is not None:
            out[column] = index
    return out
