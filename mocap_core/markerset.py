"""Marker sets are data: a name and an ordered list of canonical labels."""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

CMU41_LABELS: tuple[str, ...] = tuple(
    "LFHD RFHD LBHD RBHD C7 T10 CLAV STRN RBAC LSHO LUPA LELB LFRM LWRA LWRB LFIN "
    "RSHO RUPA RELB RFRM RWRA RWRB RFIN LFWT RFWT LBWT RBWT LTHI LKNE LSHN LANK LHEE "
    "LTOE LMT5 RTHI RKNE RSHN RANK RHEE RTOE RMT5".split()
)

# Markers that define the body frame (origin and heading).
ORIGIN_MARKER = "C7"
LEFT_SHOULDER = "LSHO"
RIGHT_SHOULDER = "RSHO"


@dataclass(frozen=True)
class MarkerSet:
    name: str
    labels: tuple[str, ...]

    def __post_init__(self) -> None:
        if len(set(self.labels)) != len(self.labels):
            raise ValueError(f"marker set {self.name!r} has duplicate labels")
        if not self.labels:
            raise ValueError(f"marker set {self.name!r} is empty")

    def __len__(self) -> int:
        return len(self.labels)

    def index(self, label: str) -> int:
        return self.labels.index(label)

    def has_body_frame_markers(self) -> bool:
        return all(m in self.labels for m in (ORIGIN_MARKER, LEFT_SHOULDER, RIGHT_SHOULDER))

    def to_dict(self) -> dict:
        return {"name": self.name, "labels": list(self.labels)}

    @classmethod
    def from_dict(cls, data: dict) -> MarkerSet:
        return cls(name=str(data["name"]), labels=tuple(str(x) for x in data["labels"]))


CMU41 = MarkerSet("cmu41", CMU41_LABELS)

# Plug-in-Gait full body with the Oxford multi-segment foot: the 59 physical markers of the
# gait_pig takes (head, spine, arms, pelvis, legs, feet). Model outputs stored as points in the
# same files (angles, forces, moments, powers, joint centres, centre of mass, segment axes such as
# HEDO/HEDA/PELO) are not markers and are left out.
PIG59_LABELS: tuple[str, ...] = tuple(
    "LFHD RFHD LBHD RBHD C7 T2 T6 T10 T12 RBAK CLAV STRN "
    "LSHO LELB LWRA LWRB LFIN RSHO RELB RWRA RWRB RFIN SACR RASI LASI "
    "LTHI LKNE LHFB LTUB LTIB LSHN LANK LHEE LCPG LLCA LSTL LNAV LP1M LP5M LD5M LTOE LHLX "
    "RTHI RKNE RHFB RTUB RTIB RSHN RANK RHEE RCPG RLCA RSTL RNAV RP1M RP5M RD5M RTOE RHLX".split()
)
PIG59 = MarkerSet("pig59", PIG59_LABELS)
BUILTIN_MARKER_SETS = {CMU41.name: CMU41, PIG59.name: PIG59}


def canonical_label(raw: str) -> str:
    """Strip a subject prefix (``Male:LFHD`` -> ``LFHD``) and surrounding blanks."""
    return raw.strip().rsplit(":", 1)[-1].strip()


def is_unlabelled(label: str) -> bool:
    """Vicon writes unlabelled trajectories as ``*0``, ``*1``, ..."""
    return label.startswith("*") or label == ""


def builtin_marker_set(name: str) -> MarkerSet:
    try:
        return BUILTIN_MARKER_SETS[name]
    except KeyError:
        known = ", ".join(sorted(BUILTIN_MARKER_SETS))
        raise ValueError(f"unknown marker set {name!r} (built in: {known})") from None


def infer_marker_set(label_lists: Iterable[Sequence[str]], name: str = "inferred") -> MarkerSet:
    """Labels present in every file, in the order of the first file."""
    lists = [[canonical_label(x) for x in labels] for labels in label_lists]
    if not lists:
        raise ValueError("cannot infer a marker set from no files")
    common = set(lists[0])
    for labels in lists[1:]:
        common &= set(labels)
    ordered: list[str] = []
    for label in lists[0]:
        if label in common and not is_unlabelled(label) and label not in ordered:
            ordered.append(label)
    if not ordered:
        raise ValueError("the files share no marker labels")
    return MarkerSet(name, tuple(ordered))


# A file's markers fit a set when they match it at least this well (shared markers / markers in
# either), or when the file holds at least NEARLY_ALL_MARKERS of the set's markers whatever else
# it carries (a CMU take with the 41 markers and the points of a bone model, LFEM1..LFEM16, PEL0).
MIN_SET_MATCH = 0.5
NEARLY_ALL_MARKERS = 0.9


def set_match(labels: Iterable[str], marker_set: MarkerSet) -> float:
    """Jaccard overlap of a file's marker labels and a marker set: a Plug-in-Gait take shares
    30 labels with cmu41 (0.43) but all 59 with pig59 (1.0)."""
    mine, theirs = set(labels), set(marker_set.labels)
    return len(mine & theirs) / len(mine | theirs) if mine | theirs else 0.0


def set_coverage(labels: Iterable[str], marker_set: MarkerSet) -> float:
    """Share of the set's markers that the file has (whatever else it has)."""
    return len(set(labels) & set(marker_set.labels)) / len(marker_set)


def fits_set(labels: Iterable[str], marker_set: MarkerSet) -> bool:
    """Whether a model of ``marker_set`` may fill a file with these marker labels."""
    labels = set(labels)
    return set_match(labels, marker_set) >= MIN_SET_MATCH or set_coverage(labels, marker_set) >= NEARLY_ALL_MARKERS


def best_marker_set(
    labels: Iterable[str], candidates: Iterable[MarkerSet], gaps: Mapping[str, int] | None = None
) -> MarkerSet | None:
    """The candidate set whose model should fill a file with these marker labels, or None if
    none fits (``fits_set``). ``gaps`` (label -> the file's missing samples of that marker) routes
    on what would be filled: the set that holds most of the file's missing samples wins, then the
    best match. A Plug-in-Gait take with gaps in LASI, RASI, LTIB, RTIB and RBAK goes to pig59
    even where it shares more labels with cmu41, which has none of those markers."""
    labels = list(labels)
    gaps = gaps or {}
    scored = [
        (sum(n for label, n in gaps.items() if label in c.labels), set_match(labels, c), c)
        for c in candidates
        if fits_set(labels, c)
    ]
    return max(scored, key=lambda item: item[:2])[2] if scored else None
