"""The adaptive filler's passes on helper threads: the same fills, errors still raised."""

import threading

import numpy as np
import pytest

from mocap_core import CMU41
from mocap_core.evaluation.protocol import window_gaps
from mocap_core.fillers.adaptive import AdaptiveFiller
from mocap_core.fillers.adaptive_pass import InlineExecutor, executor_for
from mocap_core.kernels.rigid import rigid_bridge


def _gapped(take, n_missing, seed=0):
    removed = window_gaps(take.n_frames, take.n_markers, n_missing, round(take.frame_rate), seed) & take.observed
    return take.with_missing(removed)


def test_threads_give_the_same_fill_and_std(liu_model_small, sample_takes):
    take = sample_takes["85_02.c3d"]
    gapped = _gapped(take, 10)
    never_seen = np.zeros(take.observed.shape, dtype=bool)
    never_seen[:, CMU41.index("LTHI")] = True  # also the pass of the markers the take never shows
    for case in (gapped, gapped.with_missing(never_seen & gapped.observed)):
        one = AdaptiveFiller(prior_model=liu_model_small, n_threads=1).fill(case)
        assert one.filled.sum() > 0
        for n_threads in (2, 3):
            more = AdaptiveFiller(prior_model=liu_model_small, n_threads=n_threads).fill(case)
            np.testing.assert_array_equal(one.take.positions, more.take.positions)
            np.testing.assert_array_equal(one.std_mm, more.std_mm)


def test_executors_run_where_they_say():
    caller = threading.get_ident()
    with executor_for(2) as pool:
        assert pool.submit(threading.get_ident).result() != caller
    assert InlineExecutor().submit(threading.get_ident).result() == caller


def test_an_error_on_a_helper_thread_reaches_the_caller(liu_model_small, sample_takes, monkeypatch):
    import mocap_core.fillers.adaptive as adaptive

    def broken(*args, **kwargs):
        raise RuntimeError("rigid bridging failed")

    monkeypatch.setattr(adaptive, "rigid_bridge", broken)
    gapped = _gapped(sample_takes["85_02.c3d"], 5)
    for n_threads in (1, 2):
        with pytest.raises(RuntimeError, match="rigid bridging failed"):
            AdaptiveFiller(prior_model=liu_model_small, n_threads=n_threads).fill(gapped)
    # the real pass's rigid bridging runs on the helper too, before the validation pass's
    calls = []

    def second_call_fails(*args, **kwargs):
        calls.append(threading.get_ident())
        if len(calls) == 1:
            raise RuntimeError("the real pass's rigid bridging failed")
        return rigid_bridge(*args, **kwargs)

    monkeypatch.setattr(adaptive, "rigid_bridge", second_call_fails)
    with pytest.raises(RuntimeError, match="real pass's rigid bridging failed"):
        AdaptiveFiller(prior_model=liu_model_small, n_threads=2).fill(gapped)
    assert calls[0] != threading.get_ident()
    with pytest.raises(ValueError, match="n_threads"):
        AdaptiveFiller(prior_model=liu_model_small, n_threads=0).fill(gapped)
