"""The real-gap scenarios (noisy borders, a jump, long takes with few gaps) and the seen / never-seen split,
on real takes."""

import numpy as np
import pytest

from mocap_core.evaluation.protocol import gap_runs
from mocap_core.evaluation.scoring import SCENARIO_GROUPS, Scenario, evaluate, scenarios, select_scenarios
from mocap_core.result import FillResult
from tests.conftest import CMU41_DIR


def _by_label(group: str) -> dict[str, Scenario]:
    return {s.label: s for s in select_scenarios(scenarios(), [group])}


def test_new_groups_are_selectable():
    assert {"noisy", "jump", "sparse"} <= set(SCENARIO_GROUPS)
    assert set(_by_label("noisy")) == {"N=5 clean borders", "N=5 borders 10 mm", "N=5 borders 40 mm"}
    with pytest.raises(ValueError, match="unknown scenario group"):
        select_scenarios(scenarios(), ["noisey"])


def test_border_ramp_moves_only_the_observed_border_samples(sample_takes):
    take = sample_takes["85_02.c3d"]
    noisy = _by_label("noisy")
    _, clean_mask, clean = noisy["N=5 clean borders"].cases(take, 4)[0]
    truth, mask, gapped = noisy["N=5 borders 10 mm"].cases(take, 4)[0]
    _, mask40, gapped40 = noisy["N=5 borders 40 mm"].cases(take, 4)[0]
    np.testing.assert_array_equal(mask, clean_mask)  # the same gaps as the clean scenario
    np.testing.assert_array_equal(mask, mask40)
    np.testing.assert_array_equal(truth.positions, take.positions)  # scored against the clean truth
    np.testing.assert_array_equal(gapped.observed, clean.observed)  # nothing removed or added
    offset = np.nan_to_num(gapped.positions - take.positions)
    moved = np.linalg.norm(offset, axis=-1) > 1e-9
    # only samples within 3 frames of a gap, never a removed one
    near = np.zeros_like(mask)
    runs = gap_runs(mask)
    for marker, start, stop in runs:
        near[max(0, start - 3) : start, marker] = True
        near[stop : stop + 3, marker] = True
    assert moved.any() and not (moved & ~near).any() and not (moved & mask).any()
    directions = []
    for marker, start, stop in runs:
        if start < 6 or stop + 6 > take.n_frames or mask[start - 6 : start, marker].any():
            continue  # a gap near the take's ends or another gap: its ramp is clipped or shared
        if mask[stop : stop + 6, marker].any():
            continue
        before = offset[start - 3 : start, marker]  # outermost first
        after = offset[stop : stop + 3, marker]  # next to the gap first
        np.testing.assert_allclose(np.linalg.norm(before, axis=-1), [10 / 3, 20 / 3, 10], atol=1e-9)
        np.testing.assert_allclose(np.linalg.norm(after, axis=-1), [10, 20 / 3, 10 / 3], atol=1e-9)
        unit = after[0] / 10
        np.testing.assert_allclose(before[-1] / 10, unit, atol=1e-12)  # one direction per gap
        directions.append(unit)
    assert len(directions) >= 3
    assert min(np.linalg.norm(directions[0] - d) for d in directions[1:]) > 1e-3  # random per gap
    offset40 = np.nan_to_num(gapped40.positions - take.positions)
    np.testing.assert_allclose(offset40, 4 * offset, atol=1e-9)  # up to 40 mm along the same directions


def test_jump_moves_exactly_the_second_half(sample_takes):
    take = sample_takes["85_02.c3d"]
    (jump,) = _by_label("jump").values()
    truth, mask, gapped = jump.cases(take, 0)[0]
    half = take.n_frames // 2
    np.testing.assert_array_equal(truth.positions[:half], take.positions[:half])
    shift = truth.positions[half:] - take.positions[half:]
    vector = shift[0, 0]
    assert np.linalg.norm(vector) == pytest.approx(1000.0)
    np.testing.assert_allclose(shift[take.observed[half:]], np.broadcast_to(vector, shift[take.observed[half:]].shape))
    np.testing.assert_array_equal(gapped.positions[gapped.observed], truth.positions[gapped.observed])
    assert mask.sum(axis=1).max() == 5 and not (mask & ~take.observed).any()


@pytest.mark.skipif(not CMU41_DIR.is_dir(), reason="../shared/data/cmu41 is not present")
def test_sparse_picks_only_long_takes_and_one_gap_per_marker(cmu_takes):
    (sparse,) = _by_label("sparse").values()
    for name, take in cmu_takes.items():
        cases = sparse.cases(take, 1)
        if take.n_frames < 20 * take.frame_rate:
            assert cases == [], name
            continue
        assert len(cases) == 3, name
        masks = [mask for _, mask, _ in cases]
        assert not np.array_equal(masks[0], masks[1])  # several draws
        for mask in masks:
            runs = gap_runs(mask)
            assert len(runs) == 5 and len({m for m, _, _ in runs}) == 5  # 5 markers, one gap each
            assert all(stop - start == 240 for _, start, stop in runs if take.observed[start:stop, _].all())
        np.testing.assert_array_equal(masks[0], sparse.cases(take, 1)[0][1])  # deterministic
    assert sum(t.n_frames >= 20 * t.frame_rate for t in cmu_takes.values()) >= 2


class _SeenOffsets:
    """Truth plus ``seen`` mm on x for markers the input shows, plus ``never`` mm for the others."""

    def __init__(self, truth, seen, never):
        self.truth, self.seen, self.never = truth, seen, never

    def fill(self, take):
        offset = np.where(take.observed.any(axis=0), self.seen, self.never)
        est = self.truth.positions.copy()
        est[..., 0] += offset
        est = np.where(take.observed[..., None], take.positions, est)
        missing = ~take.observed
        return FillResult(take.with_positions(est), missing, np.zeros_like(missing), "offsets")


def test_every_scenario_is_scored_over_seen_and_never_seen_markers(sample_takes):
    take = sample_takes["85_02.c3d"]  # 6.75 s: a 10-s gap hides its markers for the whole take
    out = evaluate([take], {"offsets": _SeenOffsets(take, 3.0, 30.0)}, seeds=[0], groups=["long"], n_jobs=1)
    never = out["scenarios"]["long"]["5 x 10 s"]["offsets"]
    assert never["never_seen"]["rmse_mm"] == pytest.approx(30.0)
    assert never["seen"]["scored_samples"] == 0 and never["rmse_mm"] == pytest.approx(30.0)
    assert never["max_error_mm"] == pytest.approx(30.0)
    seen = out["scenarios"]["long"]["1 x 2 s"]["offsets"]
    assert seen["seen"]["rmse_mm"] == pytest.approx(3.0) and seen["never_seen"]["scored_samples"] == 0
    for cell in (never, seen):  # the pooled number sums both
        assert cell["scored_samples"] == cell["seen"]["scored_samples"] + cell["never_seen"]["scored_samples"]
        pooled = cell["seen"]["sum_sq_per_seed"][0] + cell["never_seen"]["sum_sq_per_seed"][0]
        assert cell["sum_sq_per_seed"][0] == pytest.approx(pooled)
