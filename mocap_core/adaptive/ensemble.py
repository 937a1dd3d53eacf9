"""Self-validation on the take: measure each estimator's errors where the truth is known, and
combine the estimators by their measured error covariance (after Tits et al. 2018, PLoS ONE
13(7): e0199744, "MocapRecovery").

1. Validation gaps: the take's own missing pattern, shifted in time (by half the take, or a
   third or a quarter, whichever lands most of it on observed samples) so that the gaps have
   the lengths, the co-missing markers and the density of the real ones; keeping every
   other shifted gap of each marker (so the validation take has at most about 1.5 times the
   real missing share) and only samples that are observed (``adaptive.validation``).
2. Every estimator fills the validation take; its errors on the hidden samples are binned
   by the sample's distance from the gap borders, ``h = since * until / (since + until)``
   frames (the variance of a residual pinned at both borders grows like h), on a log scale.
3. Error model of estimator e at a sample of marker i in bin b (per-axis variance):
   ``v_e(i, b) = c_e(b) * f_e(i)``: the pooled mean squared error of the bin, times the
   marker's own mean ratio to it (averaged per validation gap, since the errors within one
   gap are one smooth curve), shrunk to 1 with ``prior_gaps`` pseudo gaps; optionally times
   ``(q / bin geometric mean of q) ** g`` for a per-sample guide q of the estimator (its model
   variance), g the within-bin slope of log squared error on log q, fitted here. Bins
   without validation samples take the nearest lower bin's value (errors grow with h).
4. Combination: per bin the pooled correlation R_b of the estimators' normalised errors; at
   each sample, with S = diag(sqrt(v)), the minimum-variance unbiased weights
   ``w = (S R S)^-1 1 / 1^T (S R S)^-1 1``, clipped at 0 and renormalised (no extrapolation
   beyond the estimators), and variance ``w^T S R S w``. An estimator without an estimate at
   a sample gets no weight there.
5. Calibration of the combined variance: ``adaptive.calibration``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mocap_core.adaptive.scaled_correlation import ScaledCorrelation, pairwise_correlation
from mocap_core.kernels.continuity import pinned_distance
from mocap_core.tuned import DISTANCE_BIN_EDGES_S

N_BINS = len(DISTANCE_BIN_EDGES_S) + 1  # distance bins of the error model
COMBINE_CHUNK = 65536  # samples combined at once: bounds the work arrays


def distance_bins(observed: np.ndarray, frame_rate: float) -> np.ndarray:
    """(frames, markers) bin of h on a log scale (N_BINS bins)."""
    return np.searchsorted(DISTANCE_BIN_EDGES_S * frame_rate, pinned_distance(observed))


@dataclass(frozen=True)
class Samples:
    """The members' estimates (or errors) at s samples, with what the error model needs of each sample."""

    estimates: np.ndarray  # (K, s, 3) NaN where a member has none
    bins: np.ndarray  # (s,) distance bin (``distance_bins``)
    markers: np.ndarray  # (s,) marker
    guide: np.ndarray  # (K, s) each member's per-sample guide to its error variance (NaN = none)
    scale: np.ndarray | None = None  # (K, s) factors of the variances (probes' gap factors)
    gaps: np.ndarray | None = None  # (s,) the gap of every sample

    def arrays(self) -> tuple:
        """(estimates, bins, markers, guide, scale, gaps), not copied."""
        return self.estimates, self.bins, self.markers, self.guide, self.scale, self.gaps

    def rows(self, index: np.ndarray) -> Samples:
        """The samples ``index`` (a boolean mask or indices)."""
        return Samples(
            self.estimates[:, index],
            self.bins[index],
            self.markers[index],
            self.guide[:, index],
            None if self.scale is None else self.scale[:, index],
            None if self.gaps is None else self.gaps[index],
        )


@dataclass(frozen=True)
class ErrorModel:
    bin_mse: np.ndarray  # (K, bins) per-axis mean squared error per estimator and bin
    marker_factor: np.ndarray  # (K, markers)
    correlation: np.ndarray  # (bins, K, K)
    calibration: np.ndarray  # (bins,) combined variance factor
    exponent: np.ndarray  # (K,) power of the per-sample guide
    guide_centre: np.ndarray  # (K, bins) geometric mean of the guide per bin
    spread_exponent: float = 0.0  # power of the gap's disagreement ratio (calibration.fit_spread)
    spread_centre: float = 1.0  # its geometric mean over the validation gaps
    robust_gaps: bool = False  # distrust, per gap, a member far from the others (see combine)
    members: tuple[str, ...] = ()  # the members' names, in the order of the rows above
    radius: np.ndarray | None = None  # (bins,) 95 % radius over the std (adaptive.radius)

    def variances(self, bins: np.ndarray, markers: np.ndarray, guide: np.ndarray) -> np.ndarray:
        """(K, s) per-axis error variance of every estimator at samples (bin, marker)."""
        return _variances(self.bin_mse, self.marker_factor, self.exponent, self.guide_centre, bins, markers, guide)

    def guide_factors(self, bins: np.ndarray, guide: np.ndarray, rows=None) -> np.ndarray:
        """(K, s), or the estimators ``rows`` of it, ``(guide / centre) ** g`` (1 where g is 0 or no guide)."""
        return _guide_factors(self.exponent, self.guide_centre, bins, guide, rows)

    def combine(self, samples: Samples) -> tuple[np.ndarray, np.ndarray]:
        """(s, 3) combined estimate and (s,) calibrated per-axis variance of ``samples`` (NaN
        where no member has an estimate); ``samples.scale`` multiplies the variances; with
        ``samples.gaps``, the variance is also scaled by the gap's disagreement ratio to the
        power ``spread_exponent``, and with ``robust_gaps``, a member that deviates from a first
        combination over a gap more than its error model expects has its variances there scaled
        up by that ratio (``_robust_scale``) before the combination."""
        estimates, bins, markers, guide, scale, gaps = samples.arrays()
        if self.robust_gaps and gaps is not None and len(gaps):
            scale = self._robust_scale(estimates, bins, markers, guide, scale, gaps)
        combined, variance, ratio = self._combine_with_spread(
            estimates, bins, markers, guide, scale, gaps if self.spread_exponent > 0 else None
        )
        if ratio is not None:
            ratio = ratio / self.spread_centre
            variance *= np.where(np.isfinite(ratio) & (ratio > 0), ratio, 1.0) ** self.spread_exponent
        return combined, variance

    def _robust_scale(self, estimates, bins, markers, guide, scale, gaps) -> np.ndarray:
        """(K, s) ``scale`` times, per gap and member, max(1, the member's squared deviation from
        the combination over the gap / the deviation its error model expects, ``S_ee - 2 (S w)_e
        + w^T S w``): the validation errors set the weights on average, but a member can fail in
        one gap far worse than its errors elsewhere say (take PCA where most markers are missing)."""
        base = np.broadcast_to(1.0 if scale is None else scale, estimates.shape[:2])
        observed, expected = np.full(base.shape, np.nan), np.full(base.shape, np.nan)
        for part, available, weight, cov, mixed in self._parts(estimates, bins, markers, guide, base):
            observed[:, part] = ((estimates[:, part] - mixed[None]) ** 2).mean(axis=2)
            cov_weight = cov.times(weight)  # (S w) per sample
            own = cov.diagonal()
            due = own - 2 * cov_weight + np.einsum("sk,sk->s", weight, cov_weight)[:, None]
            expected[:, part] = np.where(available.T, np.maximum(due, 1e-12 * own), np.nan).T  # round-off floor
        ok = np.isfinite(observed) & np.isfinite(expected)
        (obs_sum, exp_sum), index = _per_gap_sums(np.where(ok, [observed, expected], 0.0), gaps)
        with np.errstate(invalid="ignore", divide="ignore"):
            ratio = np.where(exp_sum > 0, obs_sum / exp_sum, 1.0)
        return base * np.maximum(ratio, 1.0)[:, index]

    def combine_with_spread(self, samples: Samples) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """``combine`` without the spread guide and the robust weights, and (s,) for every sample
        its gap's disagreement ratio (None without ``samples.gaps``): how far the estimators
        spread around their combination (weighted mean squared deviation) over how far their
        error model expects them to (``sum_e w_e S_ee - w^T S w``); NaN where only one has one."""
        return self._combine_with_spread(*samples.arrays())

    def _combine_with_spread(self, estimates, bins, markers, guide, scale=None, gaps=None):
        n = len(bins)
        combined, variance, spread = np.full((n, 3), np.nan), np.full(n, np.nan), np.zeros((3, n))
        for part, available, weight, cov, mixed in self._parts(estimates, bins, markers, guide, scale):
            quadratic = cov.quadratic(weight)
            spread[:, part] = _spread_terms(estimates[:, part], mixed, weight, cov.diagonal(), quadratic)
            some = available.any(axis=0)
            combined[part][some] = mixed[some]
            variance[part][some] = (self.calibration[bins[part]] * quadratic)[some]
        return combined, variance, None if gaps is None else _gap_ratio(*spread, gaps)

    def _parts(self, estimates, bins, markers, guide, scale):
        """For parts of at most ``COMBINE_CHUNK`` samples (bounding the work arrays): the
        part, and its availability, weights, error covariance (see ``_weights``) and combination."""
        for part in (slice(at, at + COMBINE_CHUNK) for at in range(0, len(bins), COMBINE_CHUNK)):
            part_scale = None if scale is None else np.broadcast_to(scale, estimates.shape[:2])[:, part]
            args = estimates[:, part], bins[part], markers[part], guide[:, part], part_scale
            available, weight, cov = self._weights(*args)
            mixed = np.einsum("ks,skc->sc", weight.T, np.nan_to_num(estimates[:, part]).transpose(1, 0, 2))
            yield part, available, weight, cov, mixed

    def _weights(self, estimates, bins, markers, guide, scale=None):
        """Which estimators have an estimate (K, s), the minimum-variance weights (s, K) and
        the error covariance (``ScaledCorrelation``)."""
        k = estimates.shape[0]
        available = ~np.isnan(estimates[..., 0])  # (K, s)
        var = self.variances(bins, markers, guide) * (1.0 if scale is None else scale)
        std = np.sqrt(np.where(available, var, 1.0))
        # an estimator without an estimate is cut loose (no correlation, weight 0): it must not
        # sway the others' weights. cov = D R D, so cov^-1 1 = D^-1 R^-1 D^-1 1: the samples that
        # share a bin and the available estimators share one inverse of the masked correlation
        # (positive definite already; the ridge of a millionth of a millionth only guards it)
        key = bins * 2**k + (available.T * 2 ** np.arange(k)).sum(axis=1)
        groups, index = np.unique(key, return_inverse=True)
        group_available = (groups[:, None] // 2 ** np.arange(k)) % 2 == 1
        both = group_available[:, :, None] & group_available[:, None, :]
        eye = np.eye(k, dtype=bool)
        masked = np.where(both | eye, self.correlation[groups // 2**k], 0.0) + 1e-12 * eye  # (groups, K, K)
        cov = ScaledCorrelation(std.T, masked, index.ravel())
        inv_one = np.where(available.T, cov.solve(np.ones((len(bins), k))), 0.0)  # (s, K)
        total = inv_one.sum(axis=1)
        weight = inv_one / np.where(total > 0, total, 1.0)[:, None]
        weight = np.maximum(weight, 0.0)  # no extrapolation beyond the estimators: negative weights
        kept = weight.sum(axis=1)  # would amplify a misjudged correlation
        weight /= np.where(kept > 0, kept, 1.0)[:, None]
        return available, weight, cov


def _spread_terms(estimates, combined, weight, variances, quadratic) -> np.ndarray:
    """(3, s) the estimators' observed and expected spread around their combination, and the
    weighted mean of their variances that the expected one is a difference of (``variances``
    (s, K) their error variances, ``quadratic`` (s,) the combination's, wᵀ S w)."""
    deviation = (np.nan_to_num(estimates - combined[None]) ** 2).mean(axis=2)  # (K, s)
    observed = (weight.T * deviation).sum(axis=0)
    weighted = (weight * variances).sum(axis=1)
    return np.stack([observed, weighted - quadratic, weighted])


def _gap_ratio(observed, expected, weighted, gaps) -> np.ndarray:
    """(s,) per sample, its gap's observed over expected spread of the estimators; NaN where the
    expected spread is round-off of the gap's own variances (one member: w = 1, Σ w S - wᵀ S w = 0)."""
    if len(gaps) == 0:
        return np.zeros(0)
    (obs_sum, exp_sum, own_sum), index = _per_gap_sums(np.stack([observed, expected, weighted]), gaps)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(exp_sum > 1e-12 * own_sum, obs_sum / exp_sum, np.nan)[index]


def _per_gap_sums(values: np.ndarray, gaps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``values`` (..., s) summed over the samples of each gap (..., gaps), and (s,) every sample's
    gap index (gaps numbered in sorted order)."""
    _, index = np.unique(gaps, return_inverse=True)
    index = index.ravel()
    rows = values.reshape(-1, values.shape[-1])
    sums = np.stack([np.bincount(index, weights=row, minlength=int(index.max()) + 1) for row in rows])
    return sums.reshape(*values.shape[:-1], -1), index


def fill_empty_bins(values: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Bins without samples take the nearest lower populated bin (else the nearest higher)."""
    out = values.copy()
    populated = np.flatnonzero(counts > 0)
    for b in range(len(out)):
        if counts[b] == 0:
            lower = populated[populated < b]
            out[b] = out[lower[-1]] if len(lower) else out[populated[populated > b][0]]
    return out


def _guide_factors(exponent, centre, bins, guide, rows=None) -> np.ndarray:
    """(K, s), or the estimators ``rows`` of it, ``(guide / centre) ** g`` (1 where g is 0 or no guide)."""
    rows = range(len(exponent)) if rows is None else rows
    out = np.ones((len(rows), len(bins)))
    for at, e in enumerate(rows):
        if exponent[e] != 0.0:  # most members: no guide, or no slope on it
            rel = guide[e] / centre[e, bins]
            out[at] = np.where(np.isfinite(rel) & (rel > 0), rel, 1.0) ** exponent[e]
    return out


def _variances(bin_mse, marker_factor, exponent, centre, bins, markers, guide) -> np.ndarray:
    """(K, s) per-axis error variances: bin MSE times marker factor times guide factor."""
    return bin_mse[:, bins] * marker_factor[:, markers] * _guide_factors(exponent, centre, bins, guide)


def error_statistics(
    errors: Samples, n_markers: int, prior_gaps: float, robust_gaps: bool = False, members: tuple[str, ...] = ()
) -> ErrorModel:
    """The error model of ``calibration.fit_error_model`` before calibration (calibration 1), from
    the members' ``errors`` at validation samples (``errors.gaps``: the validation gap of each)."""
    errors, bins, markers, guide, _, runs = errors.arrays()
    k = errors.shape[0]
    n_bins = N_BINS
    sq = (errors**2).mean(axis=2)  # per-axis squared error (K, s)
    bin_mse = np.ones((k, n_bins))
    factor = np.ones((k, n_markers))
    exponent = np.zeros(k)
    centre = np.ones((k, n_bins))
    n_runs = int(runs.max()) + 1
    run_marker = np.zeros(n_runs, dtype=np.int64)
    run_marker[runs] = markers
    for e in range(k):
        ok = ~np.isnan(sq[e])
        if not ok.any():
            bin_mse[e] = 1e12
            continue
        counts = np.bincount(bins[ok], minlength=n_bins)
        usable = ok & np.isfinite(guide[e]) & (guide[e] > 0)
        if usable.sum() > 10:
            log_q = np.log(guide[e, usable])
            log_e = np.log(sq[e, usable] + 1e-6)
            b_u = bins[usable]
            n_u = np.maximum(np.bincount(b_u, minlength=n_bins), 1)
            q_mean = np.bincount(b_u, weights=log_q, minlength=n_bins) / n_u
            e_mean = np.bincount(b_u, weights=log_e, minlength=n_bins) / n_u
            dq, de = log_q - q_mean[b_u], log_e - e_mean[b_u]
            exponent[e] = float(np.clip((dq * de).sum() / max(float((dq * dq).sum()), 1e-12), 0.0, 1.0))
            centre[e] = np.exp(fill_empty_bins(q_mean, np.bincount(b_u, minlength=n_bins)))
        adjusted = sq[e, ok] / _guide_factors(exponent, centre, bins[ok], guide[:, ok], [e])[0]
        sums = np.bincount(bins[ok], weights=adjusted, minlength=n_bins)
        bin_mse[e] = np.maximum(fill_empty_bins(sums / np.maximum(counts, 1), counts), 1e-6)
        ratio = adjusted / bin_mse[e, bins[ok]]
        r_count = np.bincount(runs[ok], minlength=n_runs)
        r_mean = np.bincount(runs[ok], weights=ratio, minlength=n_runs) / np.maximum(r_count, 1)
        has = r_count > 0
        m_sum = np.bincount(run_marker[has], weights=r_mean[has], minlength=n_markers)
        m_count = np.bincount(run_marker[has], minlength=n_markers)
        factor[e] = (m_sum + prior_gaps) / (m_count + prior_gaps)
    var = _variances(bin_mse, factor, exponent, centre, bins, markers, guide)  # (K, s)
    z = errors / np.sqrt(var)[..., None]  # (K, s, 3)
    correlation = np.tile(np.eye(k), (n_bins, 1, 1))
    for b in range(n_bins):
        correlation[b] = pairwise_correlation(z[:, bins == b])
    ones = np.ones(n_bins)
    return ErrorModel(bin_mse, factor, correlation, ones, exponent, centre, robust_gaps=robust_gaps, members=members)
