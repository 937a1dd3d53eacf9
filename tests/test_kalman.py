"""The low-dimensional Kalman smoother (Burke & Lasenby 2016) on real cmu41 takes."""

import numpy as np
import pytest
from sklearn.base import clone

from mocap_core import CMU41, LinearInterpolationFiller, read_take
from mocap_core.evaluation.protocol import rmse_per_marker, single_gaps, window_gaps
from mocap_core.fillers.kalman import KalmanSmootherFiller
from tests.conftest import CMU41_DIR


@pytest.fixture(scope="module")
def take():
    path = CMU41_DIR / "02_05.c3d"
    if not path.is_file():
        pytest.skip("../shared/data/cmu41 is not present")
    return read_take(path, CMU41)


def _two_second_gaps(take, n_markers=5, seed=0):
    return single_gaps(take.n_frames, take.n_markers, n_markers, round(2 * take.frame_rate), seed) & take.observed


def _check_merge(result, gapped):
    observed = gapped.observed
    assert np.array_equal(result.take.positions[observed], gapped.positions[observed])
    np.testing.assert_array_equal(result.filled | result.unfilled, ~observed)
    assert not np.isnan(result.take.positions[result.filled]).any()


def _fills_all_and_beats_linear(take, removed):
    gapped = take.with_missing(removed)
    result = KalmanSmootherFiller().fit().fill(gapped)
    _check_merge(result, gapped)
    assert result.n_unfilled == 0
    ours = rmse_per_marker(take.positions, result.take.positions, removed)
    linear = rmse_per_marker(take.positions, LinearInterpolationFiller().fit().fill(gapped).take.positions, removed)
    assert ours < 0.5 * linear, (ours, linear)


def test_two_second_gaps_beat_linear_interpolation(take):
    removed = _two_second_gaps(take)
    assert take.with_missing(removed).observed.all(axis=1).sum() > 100  # complete frames elsewhere: the paper's PCA
    _fills_all_and_beats_linear(take, removed)


@pytest.mark.parametrize("n_missing", [5, 10])
def test_no_complete_frame_fills_and_beats_linear_interpolation(take, n_missing):
    removed = window_gaps(take.n_frames, take.n_markers, n_missing, round(take.frame_rate), seed=0) & take.observed
    assert not take.with_missing(removed).observed.all(axis=1).any()  # the original method would have no PCA
    _fills_all_and_beats_linear(take, removed)


def test_sparse_frames_and_unseen_markers_stay_missing(take):
    short = take.with_positions(take.positions[:600])
    removed = window_gaps(short.n_frames, short.n_markers, 5, 120, seed=1) & short.observed
    removed[100:110, 3:] = True  # 3 markers left: below min_observed_markers
    removed[:, 7] = True  # never observed
    gapped = short.with_missing(removed)
    result = KalmanSmootherFiller(min_observed_markers=4).fit().fill(gapped)
    _check_merge(result, gapped)
    assert result.unfilled[100:110][removed[100:110]].all()
    assert result.unfilled[:, 7].all()
    assert result.filled[200:300][removed[200:300] & (np.arange(short.n_markers) != 7)].all()


def test_nothing_missing_returns_the_take_unchanged(take):
    complete = take.with_positions(take.positions[take.observed.all(axis=1)])
    result = KalmanSmootherFiller().fit().fill(complete)
    assert np.array_equal(result.take.positions, complete.positions) and result.n_filled == 0


def test_estimator_api():
    filler = KalmanSmootherFiller(observation_var=0.01, coordinates="centre").fit()
    assert filler.fit([]) is filler
    assert clone(filler).get_params()["observation_var"] == 0.01
    assert KalmanSmootherFiller.method == "kalman"


def _dense_rts(z, observed, mean, comps, var, q, r):
    """Textbook covariance-form Kalman filter + RTS smoother, one frame at a time."""
    n, k = len(z), len(comps)
    x, p = np.zeros(k), np.diag(var) - q
    xs, ps, pps = [], [], []
    for t in range(n):
        xp, pp = x, p + q
        cols = np.repeat(observed[t], 3)
        h = comps[:, cols].T
        if h.size:
            gain = pp @ h.T @ np.linalg.inv(h @ pp @ h.T + r * np.eye(len(h)))
            x, p = xp + gain @ (z[t, cols] - mean[cols] - h @ xp), (np.eye(k) - gain @ h) @ pp
        else:
            x, p = xp, pp
        xs.append(x)
        ps.append(p)
        pps.append(pp)
    out = np.array(xs)
    for t in range(n - 2, -1, -1):
        out[t] = xs[t] + ps[t] @ np.linalg.inv(pps[t + 1]) @ (out[t + 1] - xs[t])
    return out


def test_information_form_matches_a_textbook_smoother():
    rng = np.random.default_rng(0)
    n, markers, k = 80, 6, 4
    comps = np.linalg.qr(rng.normal(size=(3 * markers, k)))[0].T
    mean = rng.normal(size=3 * markers)
    states = np.cumsum(rng.normal(size=(n, k)), axis=0)
    z = states @ comps + mean + 0.01 * rng.normal(size=(n, 3 * markers))
    observed = np.ones((n, markers), dtype=bool)
    observed[20:40, :2] = False  # runs of one pattern (the steady-state shortcut)
    observed[50:53] = False  # frames with nothing observed
    observed[60:80:2, 4] = False  # alternating patterns
    z[np.repeat(~observed, 3, axis=1)] = np.nan
    var, q, r = np.full(k, 25.0), 0.5 * np.eye(k), 1e-2
    ours = KalmanSmootherFiller()._smooth(z, observed, mean, comps, var, q, r)
    np.testing.assert_allclose(ours, _dense_rts(z, observed, mean, comps, var, q, r), rtol=1e-5, atol=1e-6)
