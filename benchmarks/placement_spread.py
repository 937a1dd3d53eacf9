"""How differently subjects wear a marker: the spread, between subjects and between one
subject's takes, of a marker's mean position in a frame of three nearby markers.

    python benchmarks/placement_spread.py

For a marker that a take never shows, a method that learns from other subjects can do no
better than its placement spread unless placement follows from what is seen. Frame: origin
at the first reference marker, z towards the second, y normal to the plane of the third.
gait_pig's shank wands (RTIB, LTIB) and shin markers (LSHN), and a thigh marker for scale.
"""

from __future__ import annotations

import sys
import warnings
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import DATA

from mocap_core.io.c3d import read_take
from mocap_core.markerset import PIG59

FRAMES = {
    "RTIB": ("RANK", "RKNE", "RTOE"),
    "LTIB": ("LANK", "LKNE", "LTOE"),
    "LSHN": ("LANK", "LKNE", "LTOE"),
    "RTHI": ("RKNE", "RASI", "RANK"),
}


def local_mean_position(positions: np.ndarray, target: int, origin: int, towards: int, plane: int) -> np.ndarray:
    """(3,) mean position of ``target`` in the frame of the three reference markers."""
    o = positions[:, origin]
    z = positions[:, towards] - o
    z /= np.linalg.norm(z, axis=1, keepdims=True)
    y = np.cross(z, positions[:, plane] - o)
    y /= np.linalg.norm(y, axis=1, keepdims=True)
    x = np.cross(y, z)
    d = positions[:, target] - o
    return np.nanmean(np.stack([(d * x).sum(1), (d * y).sum(1), (d * z).sum(1)], axis=1), axis=0)


def main() -> int:
    index = {label: i for i, label in enumerate(PIG59.labels)}
    per_subject: dict = defaultdict(lambda: defaultdict(list))
    for path in sorted((DATA / "gait_pig").glob("*.c3d")):
        take = read_take(path, PIG59)
        for target, refs in FRAMES.items():
            args = (index[target], *(index[r] for r in refs))
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # frames without the markers
                per_subject[target][path.name[:5]].append(local_mean_position(take.positions, *args))
    print("| marker | subjects | between subjects, 3-D sd mm | within a subject's takes |")
    print("|---|---|---|---|")
    for target, subjects in per_subject.items():
        means = np.array([np.mean(v, axis=0) for v in subjects.values()])
        within = [np.sum(np.var(v, axis=0)) for v in subjects.values() if len(v) > 1]
        between = float(np.sqrt(np.sum(np.var(means, axis=0))))
        print(f"| {target} | {len(means)} | {between:.1f} | {float(np.sqrt(np.mean(within))):.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
