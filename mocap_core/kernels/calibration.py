"""Calibration of the self-validated combination (``kernels.ensemble``): the reported standard
deviation is the one measured on this take's validation gaps.

1. Per distance bin, the mean squared normalised error of the combination on the validation
   samples scales the combined variance; cross-fitted (the model of every other validation
   gap judges the rest) where there are four gaps or more, since an error model fitted to the
   very errors it is judged on understates them. ``calibration``: ``geometric`` (the mean of
   the two, the default), ``in-sample`` or ``cross-fitted``.
"""

from __future__ import annotations

import numpy as np

from mocap_core.kernels.ensemble import _BIN_EDGES_S, ErrorModel, _fill_empty_bins, error_statistics

CALIBRATIONS = ("geometric", "in-sample", "cross-fitted")


def fit_error_model(
    errors: np.ndarray,
    bins: np.ndarray,
    markers: np.ndarray,
    runs: np.ndarray,
    guide: np.ndarray,
    n_markers: int,
    prior_gaps: float,
    calibration: str = "geometric",
    calibrated: np.ndarray | None = None,
) -> ErrorModel | None:
    """``errors`` (K, s, 3) of K estimators at s validation samples (NaN where an estimator
    had none), with each sample's bin, marker, validation gap (``runs``, an id per gap) and
    each estimator's per-sample guide to its error variance (``guide`` (K, s): the model
    variance of the Gaussian, the donors' rigidity residual of the rigid fit; NaN = none).
    None when there are no validation samples. The guide enters as ``(guide / its bin's
    geometric mean) ** g``, g the within-bin regression slope of log squared error on log
    guide (clipped to [0, 1]). A marker's factor averages its gaps (errors within one gap are
    one smooth curve, not independent samples), shrunk to 1 with ``prior_gaps`` pseudo gaps.
    ``calibrated`` (s,) marks the samples the calibration is measured on (default: all)."""
    if calibration not in CALIBRATIONS:
        raise ValueError(f"calibration must be one of {CALIBRATIONS}, got {calibration!r}")
    if errors.shape[1] == 0:
        return None
    model = error_statistics(errors, bins, markers, runs, guide, n_markers, prior_gaps)
    c = np.ones(errors.shape[1], dtype=bool) if calibrated is None else calibrated
    sums, counts = _normalised_square_sums(model, errors[:, c], bins[c], markers[c], guide[:, c])
    model.calibration = _calibration(sums, counts)
    if runs.max() + 1 >= 4 and calibration != "in-sample":
        crossed = _cross_fitted_calibration(errors, bins, markers, runs, guide, n_markers, prior_gaps, c)
        model.calibration = crossed if calibration == "cross-fitted" else np.sqrt(model.calibration * crossed)
    return model


def _normalised_square_sums(model: ErrorModel, errors, bins, markers, guide) -> tuple[np.ndarray, np.ndarray]:
    """Per bin, the sum of the squared normalised errors of an uncalibrated ``model``'s
    combination, and their count."""
    n_bins = len(_BIN_EDGES_S) + 1
    combined, variance = model.combine(errors, bins, markers, guide)  # errors combine linearly
    ok = ~np.isnan(variance)
    counts = np.bincount(bins[ok], minlength=n_bins)
    sums = np.bincount(bins[ok], weights=(combined[ok] ** 2).mean(axis=1) / variance[ok], minlength=n_bins)
    return sums, counts


def _calibration(sums: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """(bins,) mean squared normalised error per bin (empty bins from their neighbours)."""
    if not counts.sum():
        return np.ones(len(counts))
    return np.maximum(_fill_empty_bins(sums / np.maximum(counts, 1), counts), 1e-3)


def _cross_fitted_calibration(errors, bins, markers, runs, guide, n_markers, prior_gaps, calibrated) -> np.ndarray:
    """Calibration measured out of sample: the error model of every other validation gap
    normalises the errors of the rest, and the other way round (fitted in sample, the weights
    and marker factors explain their own errors and the std comes out too small)."""
    n_bins = len(_BIN_EDGES_S) + 1
    sums, counts = np.zeros(n_bins), np.zeros(n_bins)
    for parity in (0, 1):
        fit, test = runs % 2 != parity, (runs % 2 == parity) & calibrated
        if not fit.any() or not test.any():
            continue
        half = error_statistics(
            errors[:, fit], bins[fit], markers[fit], runs[fit], guide[:, fit], n_markers, prior_gaps
        )
        part_sums, part_counts = _normalised_square_sums(
            half, errors[:, test], bins[test], markers[test], guide[:, test]
        )
        sums += part_sums
        counts += part_counts
    return _calibration(sums, counts)
