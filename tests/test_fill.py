import numpy as np
import pytest

from mocap_core import CMU41, GlobalPCAFiller, LinearInterpolationFiller, LiuMcMillanFiller, SplineInterpolationFiller
from mocap_core.evaluation.protocol import rmse_per_marker, window_gaps
from mocap_core.fillers.liu2006 import mixture_weights


def _gapped(take, n_missing, seed=0):
    removed = window_gaps(take.n_frames, take.n_markers, n_missing, round(take.frame_rate), seed) & take.observed
    return take.with_missing(removed), removed


@pytest.mark.parametrize("method", ["liu2006", "global-pca", "spline", "linear"])
def test_observed_samples_come_back_bit_identical(method, liu_model_small, sample_takes):
    filler = {
        "liu2006": liu_model_small,
        "global-pca": liu_model_small.as_global_pca(),
        "spline": SplineInterpolationFiller().fit(),
        "linear": LinearInterpolationFiller().fit(),
    }[method]
    gapped, removed = _gapped(sample_takes["85_02.c3d"], 10)
    result = filler.fill(gapped)
    observed = gapped.observed
    assert np.array_equal(result.take.positions[observed], gapped.positions[observed])
    assert not result.filled[observed].any()
    np.testing.assert_array_equal(result.filled | result.unfilled, removed)
    assert not np.isnan(result.take.positions[result.filled]).any()
    assert np.isnan(result.take.positions[result.unfilled]).all()


@pytest.mark.slow
@pytest.mark.parametrize("n_missing", [5, 10])
def test_liu2006_beats_interpolation_on_a_held_out_subject(n_missing, liu_model, held_out):
    gapped, removed = _gapped(held_out, n_missing)
    scores = {
        f.method: rmse_per_marker(held_out.positions, f.fill(gapped).take.positions, removed)
        for f in (liu_model, LinearInterpolationFiller().fit(), SplineInterpolationFiller().fit())
    }
    assert scores["liu2006"] < scores["linear"], scores
    assert scores["liu2006"] < scores["spline"], scores


@pytest.mark.slow
def test_global_pca_beats_interpolation_on_a_held_out_subject(training_takes, held_out):
    gapped, removed = _gapped(held_out, 8)
    glob = GlobalPCAFiller().fit(training_takes)
    ours = rmse_per_marker(held_out.positions, glob.fill(gapped).take.positions, removed)
    linear = rmse_per_marker(held_out.positions, LinearInterpolationFiller().fit().fill(gapped).take.positions, removed)
    assert ours < linear


@pytest.mark.slow
def test_same_seed_gives_same_model_and_fill(sample_takes, liu_model_small):
    again = LiuMcMillanFiller(seed=0).fit([sample_takes["02_05.c3d"]])
    a, b = liu_model_small.to_arrays(), again.to_arrays()
    assert a.keys() == b.keys()
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    gapped, _ = _gapped(sample_takes["85_02.c3d"], 10, seed=3)
    np.testing.assert_array_equal(liu_model_small.fill(gapped).take.positions, again.fill(gapped).take.positions)


def test_frames_with_too_few_markers_are_left_missing(liu_model_small, sample_takes):
    take = sample_takes["85_02.c3d"]
    removed = np.zeros(take.observed.shape, dtype=bool)
    removed[50:60, 3:] = True  # only 3 markers left in these frames
    result = liu_model_small.fill(take.with_missing(removed))
    assert result.unfilled[50:60, 3:].all()
    assert not result.unfilled[:50].any() and not result.unfilled[60:].any()


def test_mixture_weights_follow_the_history_window():
    labels = np.array([0, 0, 1, 1, 1, -1, 1])
    w = mixture_weights(labels, n_models=2, history=2)
    np.testing.assert_allclose(w[0], [1.0, 0.0])
    np.testing.assert_allclose(w[2], [2 / 3, 1 / 3])  # frames 0..2: models 0, 0, 1
    np.testing.assert_allclose(w[4], [0.0, 1.0])
    np.testing.assert_allclose(w[6], [0.0, 1.0])  # frame 5 has no model and does not vote
    np.testing.assert_allclose(w.sum(axis=1), 1.0)


def test_interpolation_holds_gaps_at_the_ends(sample_takes):
    take = sample_takes["85_02.c3d"]
    marker = CMU41.index("RTOE")
    removed = np.zeros(take.observed.shape, dtype=bool)
    removed[:40, marker] = True
    removed[-30:, marker] = True
    gapped = take.with_missing(removed)
    for filler in (LinearInterpolationFiller().fit(), SplineInterpolationFiller().fit()):
        out = filler.fill(gapped).take.positions[:, marker]
        np.testing.assert_array_equal(out[:40], np.repeat(take.positions[40:41, marker], 40, axis=0))
        np.testing.assert_array_equal(out[-30:], np.repeat(take.positions[-31:-30, marker], 30, axis=0))


@pytest.mark.slow
def test_staged_training_equals_one_call(sample_takes, liu_model_small):
    """A pipeline that caches segmentation and the forest gets exactly the same model."""
    takes = [sample_takes["02_05.c3d"]]
    staged = LiuMcMillanFiller(seed=0)
    segments = [staged.segment_take(t) for t in takes]
    poses, labels = staged.training_labels(takes, segments)
    forest = staged.fit_forest(poses, labels)
    staged.fit(takes, segments=segments, forest=forest)
    a, b = staged.to_arrays(), liu_model_small.to_arrays()
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
