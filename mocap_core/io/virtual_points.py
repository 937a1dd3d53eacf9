"""Which points of a C3D file are physical markers, and which are computed outputs stored as
points (Vicon Nexus writes Plug-in-Gait's results beside the markers). Filling a computed
point is meaningless and training on one leaks the answer, so these rules decide, in order:

1. listed in POINT:ANGLES, FORCES, MOMENTS, POWERS, SCALARS or REACTIONS (the groups that
   POINT:TYPE_GROUPS names);
2. a segment's axis points: all four of STEM+O, STEM+A, STEM+L, STEM+P (HEDO, HEDA, HEDL, HEDP);
3. a joint centre (a name ending in JC: LHJC, RKJC) or the centre of mass (CentreOfMass...);
4. a numbered copy of a marker: its label followed by digits (LHLX0 beside LHLX, LTIB1 beside
   LTIB), or followed by a lower-case v (LSTLv beside LSTL); numbered markers whose stem is
   no point (Foot_Marker1, 2001) stay markers;
5. the Oxford Foot Model's virtual points (...PROXFF, ...D1M0, ...HE1, ...FOF0-3, ...HDF0-3);
6. a scalar stored as a point: x and y exactly zero in every frame it is seen (LArchHeight);
   a sample at exactly (0, 0, 0) counts as unseen, as everywhere in mocap-fill.

What remains is the file's marker set; ``mocap-fill info`` prints it.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence

import numpy as np

_AXES = ("O", "A", "L", "P")
_NUMBERED = re.compile(r"^(?P<stem>.+?)(?P<number>\d+)$")
_OXFORD_FOOT_VIRTUAL = re.compile(r"^[LR](PROXFF|D1M0|HE1|FOF\d|HDF\d)$", re.IGNORECASE)


def virtual_labels(labels: Sequence[str], model_outputs: Iterable[str] = ()) -> set[str]:
    """The labels (canonical) that rules 1-5 mark as computed, not captured."""
    present = set(labels)
    out = set(model_outputs) & present
    for label in present:
        stem = label[:-1]
        if label[-1:] in _AXES and len(stem) >= 3 and all(stem + axis in present for axis in _AXES):
            out.add(label)
        if label.upper().endswith("JC") or label.lower().startswith(("centreofmass", "centerofmass")):
            out.add(label)
        if _OXFORD_FOOT_VIRTUAL.match(label):
            out.add(label)
        if label.endswith("v") and label[:-1] in present:
            out.add(label)
        numbered = _NUMBERED.match(label)
        if numbered and numbered.group("stem") in present:
            out.add(label)
    return out


def scalar_points(labels: Sequence[str], positions: np.ndarray) -> set[str]:
    """Rule 6: labels whose (frames, points, 3) positions have x = y = 0 wherever seen."""
    out = set()
    for column, label in enumerate(labels):
        xyz = positions[:, column]
        seen = ~np.isnan(xyz).any(axis=1) & np.any(xyz != 0, axis=1)
        if seen.any() and not np.any(xyz[seen, :2]):
            out.add(label)
    return out
