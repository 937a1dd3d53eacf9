"""Self-validation on every k-th frame of a long take (``validation_frames``)."""

import numpy as np
import pytest

from mocap_core.adaptive import AdaptiveFiller
from mocap_core.adaptive.validation import validation_rows
from mocap_core.evaluation.protocol import rmse_per_marker, window_gaps


def test_validation_rows_thin_out_a_longer_take():
    assert validation_rows(5000, None) == slice(None)
    assert validation_rows(2000, 2500) == slice(None)
    assert validation_rows(5000, 2500.0) == slice(None, None, 2)  # settings arrive as floats
    assert validation_rows(20000, 2500) == slice(None, None, 8)
    assert len(range(4499)[validation_rows(4499, 1500)]) <= 1500
    with pytest.raises(ValueError, match="validation_frames must be at least 100"):
        validation_rows(5000, 50)


@pytest.mark.slow
def test_a_budget_as_long_as_the_take_changes_nothing(liu_model_small, sample_takes):
    take = next(iter(sample_takes.values()))
    gapped = take.with_missing(window_gaps(take.n_frames, take.n_markers, 8, 120, 0) & take.observed)
    default = AdaptiveFiller(prior_model=liu_model_small).fit().fill(gapped)
    budget = AdaptiveFiller(prior_model=liu_model_small, validation_frames=take.n_frames).fit().fill(gapped)
    np.testing.assert_array_equal(budget.take.positions, default.take.positions)
    np.testing.assert_array_equal(budget.std_mm, default.std_mm)


@pytest.mark.slow
def test_thinned_validation_of_a_long_take_keeps_its_accuracy(liu_model, cmu_takes):
    """85_12 (4,499 frames, subject 85 held out of training): validating on every third frame
    (1,500 frames) costs at most 3 % RMSE under the protocol at N = 10."""
    take = cmu_takes["85_12.c3d"]
    removed = window_gaps(take.n_frames, take.n_markers, 10, 120, 0) & take.observed
    gapped = take.with_missing(removed)
    rmse = {
        frames: rmse_per_marker(
            take.positions,
            AdaptiveFiller(prior_model=liu_model, validation_frames=frames).fit().fill(gapped).take.positions,
            removed,
        )
        for frames in (None, 1500)
    }
    assert rmse[1500] <= 1.03 * rmse[None], rmse


@pytest.mark.slow
def test_thinned_validation_still_models_a_marker_the_take_never_shows(liu_model, cmu_takes):
    """The never-seen marker's proxy validation runs on the same frames: RTHI hidden for the
    whole of 85_12 is still filled everywhere, with a finite std, within 1.1x the default's RMSE."""
    take = cmu_takes["85_12.c3d"]
    removed = np.zeros(take.observed.shape, dtype=bool)
    removed[:, take.labels.index("RTHI")] = True
    removed &= take.observed
    gapped = take.with_missing(removed)
    results = {f: AdaptiveFiller(prior_model=liu_model, validation_frames=f).fit().fill(gapped) for f in (None, 1500)}
    thinned = results[1500]
    assert thinned.filled[removed].all()
    assert np.isfinite(thinned.std_mm[removed]).all()
    rmse = {f: rmse_per_marker(take.positions, r.take.positions, removed) for f, r in results.items()}
    assert rmse[1500] <= 1.1 * rmse[None], rmse
