"""The adaptive filler's passes on helper threads: the same fills, errors still raised."""

import threading

import numpy as np
import pytest

from mocap_core import CMU41
from mocap_core.adaptive import AdaptiveFiller
from mocap_core.adaptive.passes import InlineExecutor, executor_for
from mocap_core.evaluation.protocol import window_gaps
from mocap_core.kernels.rigid import rigid_bridge


def _gapped(take, n_missing, seed=0):
    removed = window_gaps(take.n_frames, take.n_markers, n_missing, round(take.frame_rate), seed) & take.observed
    return take.with_missing(removed)


@pytest.mark.slow
def test_threads_give_the_same_fill_and_std(liu_model_small, sample_takes):
    take = sample_takes["85_02.c3d"]
    gapped = _gapped(take, 10)
    never_seen = np.zeros(take.observed.shape, dtype=bool)
    never_seen[:, CMU41.index("LTHI")] = True  # also the pass of the markers the take never shows
    for case in (gapped, gapped.with_missing(never_seen & gapped.observed)):
        one = AdaptiveFiller(prior_model=liu_model_small, n_threads=1).fit().fill(case)
        assert one.filled.sum() > 0
        for n_threads in (2, 3):
            more = AdaptiveFiller(prior_model=liu_model_small, n_threads=n_threads).fit().fill(case)
            np.testing.assert_array_equal(one.take.positions, more.take.positions)
            np.testing.assert_array_equal(one.std_mm, more.std_mm)


def test_executors_run_where_they_say():
    caller = threading.get_ident()
    with executor_for(2) as pool:
        assert pool.submit(threading.get_ident).result() != caller
    assert InlineExecutor().submit(threading.get_ident).result() == caller


def test_an_error_on_a_helper_thread_reaches_the_caller(liu_model_small, sample_takes, monkeypatch):
    import mocap_core.adaptive.members as adaptive

    def broken(*args, **kwargs):
        raise RuntimeError("rigid bridging failed")

    monkeypatch.setattr(adaptive, "rigid_bridge", broken)
    gapped = _gapped(sample_takes["85_02.c3d"], 5)
    for n_threads in (1, 2):
        with pytest.raises(RuntimeError, match="rigid bridging failed"):
            AdaptiveFiller(prior_model=liu_model_small, n_threads=n_threads).fit().fill(gapped)
    # the real pass's rigid bridging runs on the helper too, before the validation pass's
    calls = []

    def second_call_fails(*args, **kwargs):
        calls.append(threading.get_ident())
        if len(calls) == 1:
            raise RuntimeError("the real pass's rigid bridging failed")
        return rigid_bridge(*args, **kwargs)

    monkeypatch.setattr(adaptive, "rigid_bridge", second_call_fails)
    with pytest.raises(RuntimeError, match="real pass's rigid bridging failed"):
        AdaptiveFiller(prior_model=liu_model_small, n_threads=2).fit().fill(gapped)
    assert calls[0] != threading.get_ident()
    with pytest.raises(ValueError, match="n_threads"):
        AdaptiveFiller(prior_model=liu_model_small, n_threads=0).fit().fill(gapped)


def test_the_final_combination_in_halves_by_marker_equals_the_whole():
    """``combine_split`` combines every other marker's samples on a helper; with robust gap
    weights, the spread guide and a guide slope on, each sample's result depends on its own
    gap only, so the halves must give the whole combination (to round-off)."""
    from mocap_core.adaptive.ensemble import N_BINS, ErrorModel, Samples
    from mocap_core.adaptive.passes import combine_split

    rng = np.random.default_rng(3)
    k, s, n_markers = 4, 900, 7
    markers = rng.integers(0, n_markers, s)
    bins = rng.integers(0, N_BINS, s)
    gaps = markers * 10 + rng.integers(0, 4, s)  # gaps belong to one marker, as in a take
    corr = np.tile(0.3 * np.ones((k, k)) + 0.7 * np.eye(k), (N_BINS, 1, 1))
    model = ErrorModel(
        rng.uniform(1.0, 40.0, (k, N_BINS)),
        rng.uniform(0.5, 2.0, (k, n_markers)),
        corr,
        rng.uniform(0.8, 1.5, N_BINS),
        np.array([0.6, 1.0, 0.0, 0.0]),  # a fitted slope, a slope of 1, no guide
        rng.uniform(1.0, 9.0, (k, N_BINS)),
        spread_exponent=0.5,
        spread_centre=1.2,
        robust_gaps=True,
    )
    estimates = rng.normal(size=(k, s, 3)) * 10
    estimates[3, ::4] = np.nan
    guide = np.vstack([rng.uniform(0.5, 20.0, (2, s)), np.full((2, s), np.nan)])
    scale = rng.uniform(0.5, 2.0, (k, s))
    samples = Samples(estimates, bins, markers, guide, scale, gaps)
    whole = model.combine(samples)
    with executor_for(2) as pool:
        for executor in (pool, InlineExecutor()):
            halves = combine_split(executor, model, samples)
            for a, b in zip(whole, halves, strict=True):
                np.testing.assert_allclose(b, a, rtol=1e-12, atol=0)
    assert np.isfinite(whole[1]).all()


def test_the_fill_is_the_same_with_the_combination_in_one_piece(liu_model_small, sample_takes, monkeypatch):
    """The filler's halves against one ``combine`` of all the samples, on a real take with gaps
    and a marker it never shows."""
    import mocap_core.adaptive.combination as adaptive

    take = sample_takes["85_02.c3d"]
    gapped = _gapped(take, 10)
    never_seen = np.zeros(take.observed.shape, dtype=bool)
    never_seen[:, CMU41.index("LTHI")] = True
    case = gapped.with_missing(never_seen & gapped.observed)
    halves = AdaptiveFiller(prior_model=liu_model_small).fit().fill(case)
    calls = []

    def at_once(pool, error_model, samples):
        calls.append(len(samples.bins))
        return error_model.combine(samples)

    monkeypatch.setattr(adaptive, "combine_split", at_once)
    whole = AdaptiveFiller(prior_model=liu_model_small).fit().fill(case)
    assert len(calls) == 2 and min(calls) > 0  # the seen markers' gaps and the never-seen one
    np.testing.assert_allclose(halves.take.positions, whole.take.positions, rtol=0, atol=1e-9)
    np.testing.assert_allclose(halves.std_mm, whole.std_mm, rtol=1e-12, atol=0)
