"""The 95 % radius of a filled sample: a sphere around the filled position that holds the true
position 95 % of the time, calibrated on its own from the self-validation errors.

The errors are heavy-tailed, so a Gaussian scale fit for one std misses the 95 % level. Per
distance bin, the radius factor is a split-conformal quantile of ``|e| / std`` over the
validation samples, its finite-sample correction counting validation gaps, not samples (the
errors within a gap are one smooth curve): ``e`` the 3-D error of the combination (cross-fitted, the error model of
every other validation gap judging the rest, where there are four gaps or more; in sample
otherwise) and ``std`` the calibrated per-axis std the fill reports there. The radius of a
filled sample is its bin's factor times its std. A bin with fewer than ``MIN_BIN_GAPS``
validation gaps or ``MIN_BIN_SAMPLES`` samples takes the factor of all bins pooled; without
validation samples the Gaussian's ``CHI3_95`` applies.
"""

from __future__ import annotations

import numpy as np

from mocap_core.adaptive.ensemble import N_BINS
from mocap_core.result import FillResult, merge_estimate
from mocap_core.take import Take

COVERAGE = 0.95
CHI3_95 = 2.7954834829151074  # sqrt of the chi-square (3 degrees) 95 % quantile: a Gaussian's radius factor
MIN_BIN_GAPS = 30  # validation gaps a bin needs for a factor of its own
MIN_BIN_SAMPLES = 50


def conformal_quantile(scores: np.ndarray, coverage: float = COVERAGE, units: int | None = None) -> float:
    """The split-conformal quantile of ``scores`` from ``units`` exchangeable units (default: the
    scores): the smallest score with a share ``coverage * (units + 1) / units`` at or below it,
    the largest when that share exceeds 1 (NaN without scores)."""
    scores = np.sort(scores[np.isfinite(scores)])
    n = scores.size
    if n == 0:
        return float("nan")
    units = n if units is None else max(int(units), 1)
    rank = min(int(np.ceil(n * coverage * (units + 1) / units - 1e-9)), n)
    return float(scores[max(rank, 1) - 1])


def radius_factors(scores: np.ndarray, bins: np.ndarray, gaps: np.ndarray | None) -> np.ndarray:
    """(N_BINS,) radius factor per distance bin from the validation ``scores`` (|3-D error| / std,
    NaN where none), their ``bins`` and validation ``gaps``."""
    ok = np.isfinite(scores)
    scores, bins = scores[ok], bins[ok]
    gaps = np.arange(len(scores)) if gaps is None else gaps[ok]
    pooled = conformal_quantile(scores, units=np.unique(gaps).size)
    if not np.isfinite(pooled):
        return np.full(N_BINS, CHI3_95)
    factors = np.full(N_BINS, pooled)
    for b in range(N_BINS):
        here = bins == b
        n_gaps = np.unique(gaps[here]).size
        if here.sum() >= MIN_BIN_SAMPLES and n_gaps >= MIN_BIN_GAPS:
            factors[b] = conformal_quantile(scores[here], units=n_gaps)
    return factors


def radius_scores(errors: np.ndarray, variance: np.ndarray) -> np.ndarray:
    """(s,) the 3-D error size over the per-axis std: ``errors`` (s, 3), ``variance`` (s,) per axis."""
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.linalg.norm(errors, axis=1) / np.sqrt(variance)


def radius_mm(std: np.ndarray, factor: np.ndarray) -> np.ndarray:
    """The 95 % radius from the per-axis ``std`` and the samples' radius ``factor`` (NaN: the Gaussian's)."""
    return std * np.where(np.isfinite(factor), factor, CHI3_95)


def limited_fill(
    take: Take,
    world: np.ndarray,
    std: np.ndarray,
    factor: np.ndarray,
    method: str,
    max_std_mm: float | None,
    max_r95_mm: float | None,
) -> FillResult:
    """``take`` filled by the estimate ``world`` (frames, markers, 3) with its ``std`` and 95 %
    radius (``factor`` times the std), the samples whose std exceeds ``max_std_mm`` or whose
    radius exceeds ``max_r95_mm`` left missing (None: no limit)."""
    result = merge_estimate(take, world, method)
    std = np.where(result.filled, std, np.nan)
    r95 = radius_mm(std, factor)
    too_wide = np.zeros(result.filled.shape, dtype=bool)
    for values, limit in ((std, max_std_mm), (r95, max_r95_mm)):
        if limit is not None:
            too_wide |= values > limit
    if too_wide.any():
        result = merge_estimate(take, np.where((result.filled & too_wide)[..., None], np.nan, world), method)
        std, r95 = (np.where(result.filled, values, np.nan) for values in (std, r95))
    return FillResult(result.take, result.filled, result.unfilled, method, std_mm=std, r95_mm=r95)
