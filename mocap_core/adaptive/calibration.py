"""Calibration of the self-validated combination (``adaptive.ensemble``): the reported standard
deviation is the one measured on this take's validation gaps.

1. Per distance bin, the mean squared normalised error of the combination on the validation
   samples scales the combined variance; cross-fitted (the model of every other validation
   gap judges the rest) where there are four gaps or more, since an error model fitted to the
   very errors it is judged on understates them. ``calibration``: ``geometric`` (the mean of
   the two), ``in-sample``, ``cross-fitted`` or ``shares`` (the default: ``geometric`` times
   ``share_scale``'s factor, chosen so that the normalised validation errors' shares within
   one and two std come closest to 68 and 95 %).
   The 95 % radius is calibrated apart from these errors (``adaptive.radius``), in the model's
   ``radius``.
2. Spread guide (``fit_spread``): errors come in whole gaps that are off, and there the
   estimators disagree more than their error model expects. Per gap, the ratio of the
   estimators' observed spread around the combination to the expected one enters the
   variance as ``(ratio / its geometric mean) ** g``, g the slope of log mean squared
   normalised error on log ratio over the validation gaps (clipped to [0, 1]).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from mocap_core.adaptive.ensemble import N_BINS, ErrorModel, Samples, error_statistics, fill_empty_bins
from mocap_core.adaptive.radius import radius_factors, radius_scores
from mocap_core.tuned import SHARE_SCALES, SHARE_TARGETS, SHARE_TOLERANCES

CALIBRATIONS = ("geometric", "in-sample", "cross-fitted", "shares")
MIN_SPREAD_GAPS = 8  # validation gaps needed to fit the spread guide
MIN_SHARE_SAMPLES = 300  # normalised validation errors needed to match the shares


def fit_error_model(
    errors: Samples,
    n_markers: int,
    prior_gaps: float,
    calibration: str = "geometric",
    calibrated: np.ndarray | None = None,
    spread: bool = True,
    robust_gaps: bool = False,
    members: tuple[str, ...] = (),
) -> ErrorModel | None:
    """The calibrated error model of K members from their ``errors`` (``estimates`` (K, s, 3)
    at s validation samples, NaN where a member had none), with each sample's bin, marker,
    validation gap (``gaps``, an id per gap) and each member's per-sample guide to its error
    variance (the model variance of the Gaussian, the donors' rigidity residual of the rigid
    fit; NaN = none). None when there are no validation samples. The guide enters as
    ``(guide / its bin's geometric mean) ** g``, g the within-bin regression slope of log
    squared error on log guide (clipped to [0, 1]). A marker's factor averages its gaps
    (errors within one gap are one smooth curve, not independent samples), shrunk to 1 with
    ``prior_gaps`` pseudo gaps. ``calibrated`` (s,) marks the samples the calibration is
    measured on (default: all); ``spread``: fit the spread guide; ``robust_gaps``: see
    ``ErrorModel.combine`` (on while the calibration is measured too, so that it measures the
    combination used); ``members``: their names, kept in the model."""
    if calibration not in CALIBRATIONS:
        raise ValueError(f"calibration must be one of {CALIBRATIONS}, got {calibration!r}")
    if errors.estimates.shape[1] == 0:
        return None
    runs = errors.gaps
    model = error_statistics(errors, n_markers, prior_gaps, robust_gaps, members)
    halves = []  # (error model of every other validation gap, the samples of the rest)
    if runs.max() + 1 >= 4:
        for parity in (0, 1):
            fit, test = runs % 2 != parity, runs % 2 == parity
            halves.append((error_statistics(errors.rows(fit), n_markers, prior_gaps, robust_gaps, members), test))
    if spread and halves:
        exponent, centre = fit_spread(halves, errors)
        model = dataclasses.replace(model, spread_exponent=exponent, spread_centre=centre)
    c = np.ones(errors.estimates.shape[1], dtype=bool) if calibrated is None else calibrated
    rows = errors.rows(c)
    combined = model.combine(rows)  # errors combine linearly
    bins, gaps = rows.bins, rows.gaps
    del rows  # the members' estimates at every sample: not kept through the halves (peak memory)
    in_sample = _normalised(*combined, bins)
    factor = _calibration(*_square_sums(*in_sample))
    parts = [(in_sample, factor)]  # normalised errors and the factor that scales them
    crossed_errors = []
    if halves:
        crossed, cross_fitted, crossed_errors = _cross_fitted_calibration(model, halves, c, errors)
        if calibration != "in-sample":
            parts += [(errors_of_half, crossed) for errors_of_half in cross_fitted]
            factor = crossed if calibration == "cross-fitted" else np.sqrt(factor * crossed)
    if calibration == "shares":
        scaled = [z / np.sqrt(f[b])[:, None] for (z, b), f in parts]  # each a mean square of 1
        factor = factor * share_scale(np.concatenate(scaled)) ** 2
    radius = _radius(combined, bins, gaps, factor, crossed_errors, [test[c] for _, test in halves])
    return dataclasses.replace(model, calibration=factor, radius=radius)


def _radius(combined, bins, gaps, factor: np.ndarray, crossed_errors: list, crossed_rows: list) -> np.ndarray:
    """(bins,) the 95 % radius factors (``adaptive.radius``) of the std calibrated by ``factor``:
    the cross-fitted 3-D errors (``crossed_errors``, at the calibrated samples ``crossed_rows``,
    of ``bins`` and ``gaps``) where there are halves, else the in-sample ones (``combined``),
    over the std the fill reports."""
    error, variance = combined
    variance = variance * factor[bins]
    if not crossed_errors:
        return radius_factors(radius_scores(error, variance), bins, gaps)
    scores = np.full(len(bins), np.nan)
    for half_error, index in zip(crossed_errors, crossed_rows, strict=True):
        scores[index] = radius_scores(half_error, variance[index])
    return radius_factors(scores, bins, gaps)


def share_scale(normalised: np.ndarray) -> float:
    """The factor of the std (from ``SHARE_SCALES``) whose shares of ``normalised`` errors
    within one and two std come closest to 68 and 95 % (absolute deviations in units of the
    targets' tolerances, 5 and 3 points; ties to the factor nearest 1): heavy-tailed errors,
    scaled to a mean square of 1, hold too many within one std. 1 with fewer than
    ``MIN_SHARE_SAMPLES``."""
    size = np.abs(normalised[np.isfinite(normalised)])
    if size.size < MIN_SHARE_SAMPLES:
        return 1.0
    size = np.sort(size)
    within = [np.searchsorted(size, k * SHARE_SCALES) / size.size for k in (1, 2)]
    (one, two), (tol_one, tol_two) = SHARE_TARGETS, SHARE_TOLERANCES
    deviation = np.abs(within[0] - one) / tol_one + np.abs(within[1] - two) / tol_two + 1e-9 * np.abs(SHARE_SCALES - 1)
    return float(SHARE_SCALES[np.argmin(deviation)])


def fit_spread(halves, errors: Samples) -> tuple[float, float]:
    """The spread exponent and centre from the validation ``errors``, each half's gaps judged
    by the error model of the other half (fitted in sample, the marker factors absorb a gap's
    errors); 0 and 1 with fewer than ``MIN_SPREAD_GAPS`` usable gaps."""
    x, y = [], []
    for half, test in halves:
        part = errors.rows(test)
        combined, variance, ratio = half.combine_with_spread(part)  # errors combine linearly
        z2 = (combined**2).mean(axis=1) / variance
        _, index = np.unique(part.gaps, return_inverse=True)
        index = index.ravel()
        ok = np.isfinite(z2)
        count = np.bincount(index[ok], minlength=index.max() + 1)
        mean_z2 = np.bincount(index[ok], weights=z2[ok], minlength=len(count)) / np.maximum(count, 1)
        gap_ratio = np.full(len(count), np.nan)
        gap_ratio[index] = ratio
        use = (count > 0) & np.isfinite(gap_ratio) & (gap_ratio > 0) & (mean_z2 > 0)
        x.append(np.log(gap_ratio[use]))
        y.append(np.log(mean_z2[use]))
    x, y = np.concatenate(x), np.concatenate(y)
    if len(x) < MIN_SPREAD_GAPS:
        return 0.0, 1.0
    dx = x - x.mean()
    slope = float((dx * (y - y.mean())).sum() / max(float((dx * dx).sum()), 1e-12))
    return float(np.clip(slope, 0.0, 1.0)), float(np.exp(x.mean()))


def _normalised(combined: np.ndarray, variance: np.ndarray, bins: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(n, 3) the combination's errors ``combined`` over its std, and (n,) their ``bins``
    (samples without a combination left out)."""
    ok = ~np.isnan(variance)
    return combined[ok] / np.sqrt(variance[ok])[:, None], bins[ok]


def _square_sums(normalised: np.ndarray, bins: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per bin, the sum of the squared normalised errors (mean over the axes) and their count."""
    sums = np.bincount(bins, weights=(normalised**2).mean(axis=1), minlength=N_BINS)
    return sums, np.bincount(bins, minlength=N_BINS)


def _calibration(sums: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """(bins,) mean squared normalised error per bin (empty bins from their neighbours)."""
    if not counts.sum():
        return np.ones(len(counts))
    return np.maximum(fill_empty_bins(sums / np.maximum(counts, 1), counts), 1e-3)


def _cross_fitted_calibration(full: ErrorModel, halves, calibrated, errors: Samples) -> tuple[np.ndarray, list, list]:
    """Calibration measured out of sample: the error model of every other validation gap
    normalises the errors of the rest, and the other way round (fitted in sample, the weights
    and marker factors explain their own errors and the std comes out too small). Also each
    half's normalised errors and bins, and its (n, 3) errors at all its calibrated samples."""
    sums, counts, cross_fitted, raw = np.zeros(N_BINS), np.zeros(N_BINS), [], []
    for half, test in halves:
        half = dataclasses.replace(half, spread_exponent=full.spread_exponent, spread_centre=full.spread_centre)
        rows = errors.rows(test & calibrated)
        combined, variance = half.combine(rows)  # errors combine linearly
        raw.append(combined)
        cross_fitted.append(_normalised(combined, variance, rows.bins))
        part_sums, part_counts = _square_sums(*cross_fitted[-1])
        sums += part_sums
        counts += part_counts
    return _calibration(sums, counts), cross_fitted, raw
