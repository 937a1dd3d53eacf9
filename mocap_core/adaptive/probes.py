"""Probes: seen markers hidden to stand for missing ones, so that every estimator is measured
where, and when, the take's own gaps are.

- ``unseen_proxies``: for a marker the take never shows, its nearest seen marker (in a mean
  pose), hidden for the whole take.
- ``gap_probes``: while a marker is missing, its nearest marker that is seen throughout the
  gap, hidden over the same frames (longest gaps first, while the validation frames keep
  enough markers). Self-validation by shifted gaps (``adaptive.ensemble``) measures a
  marker's estimators at other times; a gap that falls on an unusual movement is harder for
  some estimators than for others, and only a probe at the same frames sees that.
- ``gap_factors``: per estimator and real gap, the probe's mean squared error over the error
  model's prediction for it, shrunk to 1 with ``prior_gaps`` pseudo gaps; it scales that
  estimator's error variance over the gap.
"""

from __future__ import annotations

import numpy as np

from mocap_core.adaptive.ensemble import ErrorModel, Samples
from mocap_core.kernels.gaps import gap_ids, gap_runs


def mean_pose_distances(mean_pose: np.ndarray) -> np.ndarray:
    """(m, m) distances between the markers of a mean pose (3m,): who stands for whom."""
    mean = mean_pose.reshape(-1, 3)
    return np.linalg.norm(mean[:, None] - mean[None, :], axis=2)


def unseen_proxies(observed: np.ndarray, distance: np.ndarray) -> np.ndarray:
    """(frames, markers) the samples of the seen marker nearest to each never-seen one."""
    unseen = ~observed.any(axis=0)
    seen = np.flatnonzero(~unseen)
    proxies = np.unique(seen[np.argmin(distance[np.ix_(np.flatnonzero(unseen), seen)], axis=1)])
    hidden = np.zeros_like(observed)
    hidden[:, proxies] = observed[:, proxies]
    return hidden


def gap_probes(
    observed: np.ndarray,
    available: np.ndarray,
    distance: np.ndarray,
    min_frames: int,
    max_missing_share: float,
    ids: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Probes of the gaps of ``observed`` among the ``available`` samples (those not already
    hidden for validation): (frames, markers) samples to hide, and (frames, markers) the id
    (``gap_ids`` of the missing samples) of the gap each hidden sample stands for, -1
    elsewhere. Gaps shorter than ``min_frames`` and markers never seen get no probe; a probe
    is only placed while every frame it covers keeps at least ``1 - max_missing_share`` of
    the markers. ``ids`` (frames, markers): the gap ids to report (default ``gap_ids`` of
    ``observed``'s missing samples; a thinned take passes the full take's, thinned)."""
    n_markers = observed.shape[1]
    ids = gap_ids(~observed) if ids is None else ids
    hidden = np.zeros_like(observed)
    probed = np.full(observed.shape, -1, dtype=np.int64)
    missing_count = (~available).sum(axis=1)
    nearest = np.argsort(distance, axis=1)
    gaps = [
        (b - a, a, b, i)
        for i in np.flatnonzero(observed.any(axis=0))
        for a, b in gap_runs(observed[:, i])
        if b - a >= min_frames
    ]
    for _, a, b, i in sorted(gaps, reverse=True):
        if missing_count[a:b].max() + 1 > max_missing_share * n_markers:
            continue
        free = available[a:b].all(axis=0) & ~hidden[a:b].any(axis=0)
        free[i] = False
        candidates = nearest[i][free[nearest[i]]]
        if not len(candidates):
            continue
        hidden[a:b, candidates[0]] = True
        probed[a:b, candidates[0]] = ids[a, i]
        missing_count[a:b] += 1
    return hidden, probed


def gap_factors(model: ErrorModel, errors: Samples, probed: np.ndarray, n_gaps: int, prior_gaps: float) -> np.ndarray:
    """(K, n_gaps) factor of each estimator's error variance over each real gap, from the
    ``errors`` at probe samples standing for gap ``probed`` (s,); 1 for gaps without a probe."""
    ratio = (errors.estimates**2).mean(axis=2) / model.variances(errors.bins, errors.markers, errors.guide)  # (K, s)
    out = np.ones((errors.estimates.shape[0], n_gaps))
    for e in range(errors.estimates.shape[0]):
        ok = np.isfinite(ratio[e])
        count = np.bincount(probed[ok], minlength=n_gaps)
        mean = np.bincount(probed[ok], weights=ratio[e, ok], minlength=n_gaps) / np.maximum(count, 1)
        has = count > 0
        out[e, has] = (mean[has] + prior_gaps) / (1.0 + prior_gaps)
    return out
