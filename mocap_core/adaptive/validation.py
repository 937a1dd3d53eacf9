"""Self-validation's plan: which observed samples a validation pass hides (``adaptive.ensemble``, step 1).

- ``validation_mask``: the take's own missing pattern, shifted in time, every other gap of
  each marker, on observed samples only.
- ``validation_rows``: every k-th frame of a long take (``validation_frames``).
- ``validation_plan``: those, with the probes of the real gaps and the proxies of never-seen markers.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from mocap_core.adaptive.probes import gap_probes, mean_pose_distances, unseen_proxies
from mocap_core.kernels.gaps import gap_ids, gap_runs
from mocap_core.take import Take

if TYPE_CHECKING:
    from mocap_core.adaptive.filler import AdaptiveFiller


def validation_mask(observed: np.ndarray) -> np.ndarray:
    """(frames, markers) observed samples to hide: every other gap of each marker's missing
    pattern shifted by half the take."""
    n = observed.shape[0]
    shifts = [n // 2, n // 3, (2 * n) // 3, n // 4, (3 * n) // 4]  # the one keeping most of the pattern
    shift = max(shifts, key=lambda k: int((np.roll(~observed, k, axis=0) & observed).sum()))
    shifted = np.roll(~observed, shift, axis=0)
    keep = np.zeros_like(observed)
    for marker in np.flatnonzero(shifted.any(axis=0) & ~shifted.all(axis=0)):
        for number, (start, stop) in enumerate(gap_runs(~shifted[:, marker])):
            if number % 2 == 0:
                keep[start:stop, marker] = True
    return keep & observed


MIN_VALIDATION_FRAMES = 100  # fewer validated frames hold too few validation gaps


def validation_rows(n_frames: int, max_frames: int | None) -> slice:
    """The frames self-validation runs on: all of them, or every k-th frame of a longer take
    so that at most ``max_frames`` remain (its cost grows with the take; its error model needs
    only enough gaps, and every gap of the take keeps its probes)."""
    if max_frames is None or n_frames <= max_frames:
        return slice(None)
    if max_frames < MIN_VALIDATION_FRAMES:
        raise ValueError(f"validation_frames must be at least {MIN_VALIDATION_FRAMES}, got {max_frames}")
    return slice(None, None, -(-n_frames // int(max_frames)))


@dataclass(frozen=True)
class ValidationPlan:
    """Where self-validation hides observed samples, decided before any member runs."""

    check: Take  # the take (or every k-th frame of it) the validation passes run on
    rows: slice  # the take's frames in ``check``
    hidden: np.ndarray  # (frames of check, markers) shifted gaps, and probes of the real gaps
    probed: np.ndarray | None  # the real gap each probe sample stands for (-1 elsewhere); None without probes
    real_gaps: np.ndarray  # (frames, markers) ``gap_ids`` of the take's missing samples
    proxies: np.ndarray | None  # seen markers hidden for the whole take, standing for never-seen ones


def validation_plan(take: Take, filler: AdaptiveFiller) -> ValidationPlan:
    """The validation take (every k-th frame with ``validation_frames``), its hidden samples and probes."""
    rows, real_gaps = validation_rows(take.n_frames, filler.validation_frames), gap_ids(~take.observed)
    check = take if rows == slice(None) else take.every_kth_frame(rows.step)
    hidden, probed = validation_mask(check.observed), None
    distance = mean_pose_distances(filler.body_space_.pose_prior.mean)
    if filler.gap_probes:
        min_frames, share = int(filler.short_gap_s * check.frame_rate) + 1, filler.probe_max_missing_share
        observed = check.observed
        probes, probed = gap_probes(observed, observed & ~hidden, distance, min_frames, share, real_gaps[rows])
        hidden = hidden | probes
    unseen = ~take.observed.any(axis=0)
    proxies = unseen_proxies(check.observed, distance) if unseen.any() else None
    return ValidationPlan(check, rows, hidden, probed, real_gaps, proxies)
