"""What every filler in the registry promises, checked for each one (in the style of scikit-learn's
``parametrize_with_checks``): a filler added to ``mocap_core/fillers/registry.py`` gets these checks
without a line here. The take is the bundled 85_02 (subject 85, in no training take of the model),
cut to 3 s, with the protocol's gaps and a few frames that keep only three markers."""

from __future__ import annotations

import numpy as np
import pytest

from mocap_core.evaluation.protocol import window_gaps
from mocap_core.fillers.registry import METHODS, MODEL_METHODS, build_filler, filler_settings

FRAMES = 360  # 3 s at 120 Hz


@pytest.fixture(scope="module")
def gapped(sample_takes):
    take = sample_takes["85_02.c3d"]
    short = take.with_positions(take.positions[:FRAMES])
    removed = window_gaps(short.n_frames, short.n_markers, 8, round(short.frame_rate), seed=0)
    removed[200:206, 3:] = True  # six frames with three markers: too few for the pose models
    return short.with_missing(removed & short.observed)


def _filler(method, model):
    return build_filler(method, model if method in MODEL_METHODS else None)


class _Fills(dict):
    """Per method, filled on first use (a filler that fails fails only its own checks): the filler,
    the take's positions before its fill, and the fill."""

    def __init__(self, gapped, model):
        super().__init__()
        self.gapped, self.model = gapped, model

    def __missing__(self, method):
        filler = _filler(method, self.model)
        before = self.gapped.positions.copy()
        self[method] = filler, before, filler.fill(self.gapped)
        return self[method]


@pytest.fixture(scope="module")
def filled(gapped, liu_model_small):
    return _Fills(gapped, liu_model_small)


@pytest.mark.parametrize("method", METHODS)
def test_observed_samples_come_back_unchanged_and_the_input_is_not_modified(method, gapped, filled):
    _, before, result = filled[method]
    observed = ~np.isnan(before[..., 0])
    assert np.array_equal(result.take.positions[observed], before[observed])  # bit-identical
    assert not result.filled[observed].any() and not result.unfilled[observed].any()
    assert np.array_equal(gapped.positions, before, equal_nan=True)


@pytest.mark.parametrize("method", METHODS)
def test_filled_plus_unfilled_is_what_was_missing(method, gapped, filled):
    _, _, result = filled[method]
    missing = ~gapped.observed
    assert not (result.filled & result.unfilled).any()
    np.testing.assert_array_equal(result.filled | result.unfilled, missing)
    assert np.isfinite(result.take.positions[result.filled]).all()
    assert np.isnan(result.take.positions[result.unfilled]).all()
    assert result.n_filled > 0 and result.method == method


# adaptive fills the six frames with three markers (short gaps, by spline) but gives 174 of those samples
# a NaN std, which --max-std-mm then keeps as filled
_STD_GAP = "adaptive: filled samples in frames with three markers have a NaN std"


@pytest.mark.parametrize(
    "method",
    [pytest.param(m, marks=pytest.mark.xfail(strict=True, reason=_STD_GAP)) if m == "adaptive" else m for m in METHODS],
)
def test_a_std_is_given_exactly_for_the_filled_samples(method, filled):
    _, _, result = filled[method]
    if result.std_mm is None:
        pytest.skip(f"{method} gives no uncertainty")
    assert np.isfinite(result.std_mm[result.filled]).all() and (result.std_mm[result.filled] > 0).all()
    assert np.isnan(result.std_mm[~result.filled]).all()


@pytest.mark.parametrize("method", METHODS)
def test_two_fills_are_equal(method, gapped, filled, liu_model_small):
    """The same filler twice, and a second one built alike: the same fill to the bit."""
    filler, _, first = filled[method]
    for again in (filler.fill(gapped), _filler(method, liu_model_small).fill(gapped)):
        np.testing.assert_array_equal(again.take.positions, first.take.positions)
        np.testing.assert_array_equal(again.filled, first.filled)
        np.testing.assert_array_equal(again.unfilled, first.unfilled)
        if first.std_mm is None:
            assert again.std_mm is None
        else:
            np.testing.assert_array_equal(again.std_mm, first.std_mm)


def _same_params(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(a[k] is b[k] or a[k] == b[k] for k in a)


@pytest.mark.parametrize("method", METHODS)
def test_settings_round_trip(method, liu_model_small):
    """get_params / set_params give back what they were given, a filler built from its
    get_params equals it, and the settings recorded in fill.json rebuild the same filler."""
    filler = _filler(method, liu_model_small)
    params = filler.get_params(deep=False)
    assert filler.set_params(**params) is filler
    assert _same_params(filler.get_params(deep=False), params)
    assert _same_params(type(filler)(**params).get_params(deep=False), params)
    for key, value in params.items():
        filler.set_params(**{key: value})
        assert filler.get_params(deep=False)[key] is value
    rebuilt = build_filler(method, liu_model_small if method in MODEL_METHODS else None, filler_settings(filler))
    assert _same_params(rebuilt.get_params(deep=False), params)
