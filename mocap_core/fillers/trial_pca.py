"""Trial PCA: fill gaps from the take's own marker intercorrelations, no training set.

Gløersen & Federolf (2016), PLoS ONE 11(3): e0152616 (PredictMissingMarkers), with the
reconstruction of Federolf (2013), PLoS ONE 8(10): e78689:

- coordinates relative to the mean trajectory of the markers that have no gap;
- per column: minus the mean and divided by the (population) standard deviation of the
  complete frames, times a weight exp(-d²/2σ²) (σ = ``weight_scale_mm`` = 200 mm) of the
  marker's mean distance d to the gapped marker(s); gapped markers get ``gap_marker_weight``
  (MMweight = 0.02);
- PCA of the complete frames and of the same frames with the gapped columns zeroed, each
  keeping the components whose singular values sum to ``min_cum_sv`` (99 %) of the total
  (the larger count of the two); the gapped frames, gapped columns zeroed, are mapped
  through ``M0 · V0 · (Vᵀ V0) · Vᵀ`` (the original code's order) and un-normalised;
- ``strategy="R1"``: all gapped markers at once; ``"R2"`` (the paper's default): one
  reconstruction per gapped marker in which gapped markers farther than
  ``distal_threshold`` (0.5) × its mean marker distance, and gapped markers whose gaps
  overlap its own, are dropped, so that the frames where the rest is seen are the training set.

Extension (not in the paper; ``kernels.take_pca``): a take with no complete frame (e.g. the paper's own protocol,
a fresh random set of markers missing every second), a take with no gap-free marker, or an R2
marker with fewer than ``MIN_TRAINING_FRAMES`` training frames, is filled by a per-marker
weighted PCA of the take: for each such marker, a PCA (``fallback_variance`` = 99.9 % of the
variance) of all coordinates relative to the per-frame marker centroid over the frames where
that marker is seen, each coordinate weighted by exp(-d²/2σ²) of its mean distance d to that
marker (σ = ``fallback_scale_mm`` = 250 mm); the missing coordinates of each frame come from
the seen ones by least squares regularised as the PPCA posterior mean (prior variance =
eigenvalue, noise = mean discarded eigenvalue); starting from linear interpolation, six times.
``fallback_min_weight`` (default 0: all) leaves out the coordinates whose weight is below it
(the adaptive filler's take-PCA member uses 0.01: markers farther than about 760 mm).

How it was checked: a line-by-line transcription of the MATLAB PredictMissingMarkers (as
published with the paper, Tits 2017 speed edit; same logic as pyCGM2's
``Gloersen2016GapFillingProcedure``) was run next to this module on the nine cmu41 takes with
five markers missing for 2 s each (three seeds): R1 and R2 agree with it within 0.3 % RMSE per
fill (14.52 vs 14.53 mm for R2). The extension was measured on the paper's protocol (N = 5, 10,
20 markers missing per 1-s window): 8-28 times lower RMSE than linear interpolation on cmu41 and gait_pig;
an edge-offset correction and other widths and variance shares were tried and did not help.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from sklearn.base import BaseEstimator
from sklearn.utils.validation import check_is_fitted

from mocap_core.kernels.blas import one_blas_thread
from mocap_core.kernels.take_pca import eig_descending, fill_by_take_pca, n_for_share
from mocap_core.result import FillResult, merge_estimate
from mocap_core.take import Take

MIN_TRAINING_FRAMES = 10  # fewer frames with the relevant markers seen: the extension fills the marker


def moving_centre(positions: np.ndarray, n_iterations: int = 5) -> np.ndarray:
    """(frames, 3) subject centre: mean of the observed markers, corrected for which markers
    are seen by alternately fitting per-marker offsets."""
    offsets = np.zeros((positions.shape[1], 3))
    centre = np.zeros((positions.shape[0], 3))
    for _ in range(n_iterations):
        centre = _nan_mean(positions - offsets[None], axis=1)
        offsets = np.nan_to_num(_nan_mean(positions - centre[:, None], axis=0))
    return centre


def _nan_mean(x: np.ndarray, axis: int) -> np.ndarray:
    """``np.nanmean`` without its warning where nothing is seen (NaN there): the warning
    filters are process-wide and this runs on the adaptive filler's helper threads too."""
    seen = ~np.isnan(x)
    with np.errstate(invalid="ignore", divide="ignore"):  # thread-local, unlike the filters
        return np.where(seen, x, 0.0).sum(axis=axis) / seen.sum(axis=axis)


def mean_marker_distances(positions: np.ndarray, max_frames: int = 500) -> np.ndarray:
    """(markers, markers) mean distance between markers over frames where both are seen
    (every k-th frame so that at most about ``max_frames`` are used, as in the original)."""
    p = positions[:: max(1, len(positions) // max_frames)]
    sq = (p**2).sum(axis=2)
    d = np.sqrt(np.maximum(sq[:, :, None] + sq[:, None, :] - 2 * p @ p.transpose(0, 2, 1), 0.0))
    out = _nan_mean(d, axis=0)  # NaN for marker pairs never seen together
    return np.nan_to_num(out, nan=float(np.nanmax(out)) if np.isfinite(out).any() else 0.0)


def _federolf_reconstruct(x, train, active, gap, weight, rec_rows, min_cum_sv):
    """Federolf (2013) eq. 1 on columns ``active`` (bool, over columns of x) of the training
    rows; returns the gap columns (``gap`` bool over active columns) for ``rec_rows``."""
    xt = x[train][:, active]
    mean, sd = xt.mean(axis=0), xt.std(axis=0)
    sd[sd == 0] = 1.0
    w = weight[active]
    z = (xt - mean) / sd * w
    cov = z.T @ z / max(len(z) - 1, 1)
    lam, vec = eig_descending(cov)
    obs = ~gap
    lam0, vec0 = eig_descending(cov[np.ix_(obs, obs)])  # the PCA with the gapped columns zeroed
    k = min(max(n_for_share(np.sqrt(lam), min_cum_sv), n_for_share(np.sqrt(lam0), min_cum_sv)), int(obs.sum()))
    v, v0 = vec[:, :k], vec0[:, :k]
    gain = v0 @ (v[obs].T @ v0) @ v[gap].T  # (observed, gapped) block of V0 T Vᵀ
    m0 = (x[rec_rows][:, active][:, obs] - mean[obs]) / sd[obs] * w[obs]
    return mean[gap] + (m0 @ gain) * sd[gap] / w[gap]


class TrialPCAFiller(BaseEstimator):
    """Gløersen & Federolf (2016): gaps filled from the take's own marker intercorrelations,
    with a per-marker weighted PCA where the take has no complete frame (module docstring).

    Parameters
    ----------
    strategy : {"R2", "R1"}, default "R2"
        R1: all gapped markers in one reconstruction; R2: one per gapped marker.
    min_cum_sv : float, default 0.99
        Share of the singular values' sum the PCA keeps.
    weight_scale_mm : float, default 200.0
        Width (mm) of the distance weight exp(-d²/2σ²) of a marker's columns.
    gap_marker_weight : float, default 0.02
        Weight of the gapped markers' columns.
    distal_threshold : float, default 0.5
        R2 drops gapped markers farther than this times the marker's mean marker distance.
    fallback_variance : float, default 0.999
        Share of the variance the extension's per-marker PCA keeps.
    fallback_scale_mm : float, default 250.0
        Width (mm) of the extension's distance weight.
    n_iterations : int, default 6
        Iterations of the extension, from linear interpolation (or a given start).
    min_observed_markers : int, default 4
        Frames with fewer observed markers are left missing.
    fallback_min_weight : float, default 0.0
        The extension leaves out coordinates whose distance weight is below this (0: none).
    """

    method = "trial-pca"

    def __init__(
        self,
        strategy: str = "R2",
        min_cum_sv: float = 0.99,
        weight_scale_mm: float = 200.0,
        gap_marker_weight: float = 0.02,
        distal_threshold: float = 0.5,
        fallback_variance: float = 0.999,
        fallback_scale_mm: float = 250.0,
        n_iterations: int = 6,
        min_observed_markers: int = 4,
        fallback_min_weight: float = 0.0,
    ):
        self.strategy = strategy
        self.min_cum_sv = min_cum_sv
        self.weight_scale_mm = weight_scale_mm
        self.gap_marker_weight = gap_marker_weight
        self.distal_threshold = distal_threshold
        self.fallback_variance = fallback_variance
        self.fallback_scale_mm = fallback_scale_mm
        self.n_iterations = n_iterations
        self.min_observed_markers = min_observed_markers
        self.fallback_min_weight = fallback_min_weight

    def fit(self, takes: Sequence[Take] = ()) -> TrialPCAFiller:
        """Nothing to learn from other takes."""
        self.fitted_ = True
        return self

    def fill(self, take: Take, start: np.ndarray | None = None) -> FillResult:
        """Fill ``take``; ``start`` (frames, markers, 3), an estimate of the missing samples
        (NaN where none), replaces linear interpolation as the extension's first guess."""
        check_is_fitted(self, "fitted_")
        if self.strategy not in ("R1", "R2"):
            raise ValueError(f"strategy must be 'R1' or 'R2', got {self.strategy!r}")
        estimate = np.full_like(take.positions, np.nan)
        rows = np.flatnonzero(take.observed.sum(axis=1) >= self.min_observed_markers)
        markers = np.flatnonzero(take.observed[rows].any(axis=0)) if len(rows) else rows
        if len(rows) >= 2 and len(markers) >= 3:
            p = take.positions[np.ix_(rows, markers)]
            # small matrices: a multi-threaded BLAS only adds overhead (10x slower on a busy machine)
            with one_blas_thread():
                first = None if start is None else start[np.ix_(rows, markers)]
                estimate[np.ix_(rows, markers)] = self._fill_positions(p, rows, first)
        return merge_estimate(take, estimate, self.method)

    def _fill_positions(self, p: np.ndarray, frames: np.ndarray, start: np.ndarray | None = None) -> np.ndarray:
        """(frames, markers, 3) with NaN gaps, every marker seen somewhere -> filled copy."""
        seen = ~np.isnan(p[:, :, 0])
        gapped = np.flatnonzero(~seen.all(axis=0))
        if len(gapped) == 0:
            return p
        dist = mean_marker_distances(p)
        out = p.copy()
        todo = list(gapped)
        if len(gapped) < p.shape[1] and seen.all(axis=1).sum() >= MIN_TRAINING_FRAMES:
            centre = p[:, seen.all(axis=0)].mean(axis=1)  # mean trajectory of the gap-free markers
            x = (p - centre[:, None]).reshape(len(p), -1)
            todo = self._paper(x, seen, gapped, dist, out, centre)
        if todo:
            fill_by_take_pca(
                seen,
                frames,
                np.array(todo),
                dist,
                out,
                start,
                scale_mm=self.fallback_scale_mm,
                variance_share=self.fallback_variance,
                n_iterations=self.n_iterations,
                min_weight=self.fallback_min_weight,
            )
        return out

    def _paper(self, x, seen, gapped, dist, out, centre) -> list[int]:
        """The paper's R1 or R2 into ``out``; returns the markers it could not reconstruct."""
        n_markers = seen.shape[1]
        is_gapped = np.zeros(n_markers, dtype=bool)
        is_gapped[gapped] = True
        weight = np.exp(-(dist**2) / (2 * self.weight_scale_mm**2))
        if self.strategy == "R1":
            w = weight[gapped].max(axis=0)  # nearest gapped marker
            w[gapped] = self.gap_marker_weight
            rec = np.flatnonzero(~seen.all(axis=1))
            active = np.ones(3 * n_markers, dtype=bool)
            filled = _federolf_reconstruct(
                x, seen.all(axis=1), active, np.repeat(is_gapped, 3), np.repeat(w, 3), rec, self.min_cum_sv
            )
            filled = filled.reshape(len(rec), len(gapped), 3) + centre[rec, None]
            missing = ~seen[np.ix_(rec, gapped)]
            block = out[np.ix_(rec, gapped)]
            block[missing] = filled[missing]
            out[np.ix_(rec, gapped)] = block
            return []
        left = []
        for i in gapped:
            gap_rows = ~seen[:, i]
            overlapping = is_gapped & (~seen[gap_rows]).any(axis=0)
            dropped = is_gapped & ((dist[i] > self.distal_threshold * dist[i].mean()) | overlapping)
            dropped[i] = False
            keep = ~dropped
            train = seen[:, keep].all(axis=1)
            if train.sum() < MIN_TRAINING_FRAMES:
                left.append(i)
                continue
            w = weight[i].copy()
            w[i] = self.gap_marker_weight
            gap = np.zeros(n_markers, dtype=bool)
            gap[i] = True
            rec = np.flatnonzero(gap_rows)
            filled = _federolf_reconstruct(
                x, train, np.repeat(keep, 3), np.repeat(gap[keep], 3), np.repeat(w, 3), rec, self.min_cum_sv
            )
            out[rec, i] = filled + centre[rec]
        return left
