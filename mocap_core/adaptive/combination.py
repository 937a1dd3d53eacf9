"""The adaptive filler's error models and its final combination: the members' errors measured
on the validation pass's hidden samples, and the real pass's estimates combined by them."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from mocap_core.adaptive.calibration import fit_error_model
from mocap_core.adaptive.ensemble import Samples, distance_bins
from mocap_core.adaptive.passes import PassResult, PendingPass, combine_split
from mocap_core.adaptive.probes import gap_factors
from mocap_core.adaptive.validation import ValidationPlan
from mocap_core.kernels.gaps import gap_ids
from mocap_core.take import Take

if TYPE_CHECKING:
    from mocap_core.adaptive.filler import AdaptiveFiller


def validation_error_model(
    filler: AdaptiveFiller, take: Take, hidden, checked: PendingPass, probed=None, n_gaps: int = 0, robust: bool = True
):
    """The members' error model measured on ``hidden`` observed samples of ``take`` filled by
    ``checked`` (None without any); with ``probed`` (``adaptive.probes.gap_probes``), the factors
    of the ``n_gaps`` real gaps. ``robust``: False for never-seen markers, whose one gap is the
    whole take (robust gap weights measured worse there)."""
    result = checked.result(filler.error_guides)
    t, i = np.nonzero(hidden)
    bins = distance_bins(checked.take.observed, take.frame_rate)
    samples = result.samples(t, i, bins, gaps=gap_ids(hidden)[t, i])
    names = result.names
    del result  # a long take's peak: the pass's estimates beside their errors
    errors = samples.estimates  # a copy already: made errors in place
    errors -= take.positions[t, i]
    errors = Samples(errors, samples.bins, i, samples.guide, gaps=samples.gaps)
    calibrated = None if probed is None else probed[t, i] < 0  # probes' frames are the harder ones
    robust = filler.robust_gap_weights and robust
    options = filler.calibration, calibrated, filler.spread_guide, robust, names
    error_model = fit_error_model(errors, take.n_markers, filler.validation_prior_gaps, *options)
    if probed is None or error_model is None:
        return error_model, None
    p = probed[t, i] >= 0
    return error_model, gap_factors(error_model, errors.rows(p), probed[t, i][p], n_gaps, filler.probe_prior_gaps)


def final_combination(take: Take, real: PassResult, plan: ValidationPlan, seen, unseen_model, factors, pool):
    """The real pass's members combined by the error models: ``seen`` for the markers the
    take shows (its variances scaled by the probes' gap ``factors``), ``unseen_model`` for the others."""
    world, std, factor = real.dense(real.estimates[0]), real.std.copy(), np.full(real.std.shape, np.nan)
    bins = distance_bins(take.observed, take.frame_rate)
    unseen = ~take.observed.any(axis=0)
    for model, part in ((seen, ~unseen), (unseen_model, unseen)):
        if model is None:
            continue
        t, i = np.nonzero(~take.observed & part[None, :])
        gaps = plan.real_gaps[t, i]
        scale = None if factors is None else factors[:, gaps]
        combined, variance = combine_split(pool, model, real.samples(t, i, bins, scale, gaps))
        world[t, i] = combined
        std[t, i] = np.where(np.isnan(variance), std[t, i], np.sqrt(variance))
        factor[t, i] = np.where(np.isnan(variance), np.nan, model.radius[bins[t, i]])  # radius over std
    return world, std, factor
