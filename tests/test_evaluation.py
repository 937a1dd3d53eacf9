import json

import numpy as np
import pytest

from mocap_core.evaluation.protocol import rmse_per_marker, window_gaps
from mocap_core.evaluation.scoring import Scenario, evaluate, matched_ratio, scenarios
from mocap_core.result import FillResult
from mocap_fill.cli import main
from tests.conftest import SAMPLES


class _Truth:
    """A 'method' that returns the ground truth plus a fixed offset: scoring must see it."""

    def __init__(self, truth, offset=(0.0, 0.0, 0.0)):
        self.truth, self.offset = truth, np.asarray(offset)

    def fill(self, take):
        est = np.where(take.observed[..., None], take.positions, self.truth.positions + self.offset)
        missing = ~take.observed
        return FillResult(take.with_positions(est), missing, np.zeros_like(missing), "truth")


def test_gap_pattern_is_deterministic_with_n_per_window():
    a = window_gaps(1000, 41, 8, 120, seed=4)
    b = window_gaps(1000, 41, 8, 120, seed=4)
    c = window_gaps(1000, 41, 8, 120, seed=5)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    for start in range(0, 1000, 120):
        window = a[start : start + 120]
        assert (window.sum(axis=1) == 8).all()
        assert (window == window[0]).all()  # the same markers for the whole window


def test_rmse_of_truth_is_zero_and_of_an_offset_is_the_offset(sample_takes):
    take = sample_takes["85_02.c3d"]
    mask = window_gaps(take.n_frames, take.n_markers, 5, 120, 0)
    gapped = take.with_missing(mask)
    assert rmse_per_marker(take.positions, _Truth(take).fill(gapped).take.positions, mask) == 0.0
    shifted = _Truth(take, (3.0, 4.0, 0.0)).fill(gapped).take.positions
    assert rmse_per_marker(take.positions, shifted, mask) == pytest.approx(5.0)
    out = evaluate([take], {"truth": _Truth(take), "off": _Truth(take, (0, 0, 12.0))}, missing=[5], seeds=[0, 1])
    cell = out["scenarios"]["protocol"]["N=5"]
    assert cell["truth"]["rmse_mm"] == 0.0
    assert cell["off"]["rmse_mm"] == pytest.approx(12.0)
    assert cell["off"]["filled_share"] == 1.0


class _HardMarkerZero:
    """Truth plus ``easy`` mm on x, and on marker 0 plus ``hard`` mm (None: left unfilled)."""

    def __init__(self, truth, easy, hard):
        self.truth, self.easy, self.hard = truth, easy, hard

    def fill(self, take):
        est = self.truth.positions + np.array([self.easy, 0.0, 0.0])
        est[:, 0] = np.nan if self.hard is None else self.truth.positions[:, 0] + np.array([self.hard, 0.0, 0.0])
        est = np.where(take.observed[..., None], take.positions, est)
        filled = ~take.observed & ~np.isnan(est[..., 0])
        return FillResult(take.with_positions(est), filled, ~take.observed & ~filled, "hard-marker")


def test_matched_ratio_compares_on_the_samples_both_filled(sample_takes):
    take = sample_takes["85_02.c3d"]
    methods = {"fills all": _HardMarkerZero(take, 4.0, 40.0), "skips marker 0": _HardMarkerZero(take, 6.0, None)}
    out = evaluate([take], methods, missing=[41], seeds=[0, 1], n_jobs=1)
    cells = out["scenarios"]["protocol"]["N=41"]
    # pooled over what each filled, the method that skips the hard marker looks better ...
    assert cells["fills all"]["rmse_mm"] > cells["skips marker 0"]["rmse_mm"] == pytest.approx(6.0)
    assert cells["skips marker 0"]["filled_share"] < 1.0
    # ... on the samples both filled, it is not
    assert matched_ratio(cells, "fills all", "skips marker 0") == pytest.approx(4.0 / 6.0)
    assert matched_ratio(cells, "skips marker 0", "fills all") == pytest.approx(6.0 / 4.0)


@pytest.mark.slow
def test_parallel_evaluation_gives_the_same_numbers(sample_takes, liu_model_small):
    from mocap_core.fillers.interpolation import LinearInterpolationFiller

    takes = [sample_takes["85_02.c3d"]]
    methods = {"linear": LinearInterpolationFiller().fit(), "global-pca": liu_model_small.as_global_pca()}
    one = evaluate(takes, methods, missing=[5, 10], seeds=[0, 1], n_jobs=1)
    two = evaluate(takes, methods, missing=[5, 10], seeds=[0, 1], n_jobs=2)
    for group, rows in one["scenarios"].items():
        for label, cells in rows.items():
            for name, cell in cells.items():
                np.testing.assert_array_equal(
                    two["scenarios"][group][label][name]["rmse_mm_per_seed"], cell["rmse_mm_per_seed"]
                )
    cases = sum(len(s.cases(takes[0], seed)) for s in scenarios([5, 10]) for seed in (0, 1))
    assert one["frames_filled"] == two["frames_filled"] == cases * takes[0].n_frames


def test_single_gap_scenario_gives_each_marker_one_gap(sample_takes):
    take = sample_takes["85_02.c3d"]
    single = next(s for s in scenarios([5]) if s.group == "single")
    mask = single.mask(take, 3)
    gapped_markers = np.flatnonzero(mask.any(axis=0))
    assert len(gapped_markers) == 5
    for marker in gapped_markers:
        column = mask[:, marker].astype(np.int8)
        assert column.sum() == 240 and np.count_nonzero(np.diff(column) == 1) == 1  # one 2 s gap
    assert mask.all(axis=1).sum() == 0 and (~mask.any(axis=1)).sum() > 0  # complete frames remain


def test_s1_keeps_the_ends_complete_and_s2_touches_them(sample_takes):
    take = sample_takes["85_02.c3d"]
    by_name = {s.label: s for s in scenarios([5])}
    s1, s2 = by_name["S1"].mask(take, 0), by_name["S2"].mask(take, 0)
    rate = round(take.frame_rate)
    assert not s1[:rate].any() and not s1[-rate:].any() and s1[rate:-rate].any()
    assert s2[0].sum() == 8 and s2[-1].sum() == 8  # gaps on the very first and last frames
    long = Scenario("long", "3 x 5 s", 3, 5.0).mask(take, 0)
    assert (long[: 5 * rate].sum(axis=1) == 3).all()


def test_samples_missing_in_the_original_are_never_scored(sample_takes):
    take = sample_takes["85_02.c3d"]
    hole = np.zeros(take.observed.shape, dtype=bool)
    hole[:, 0] = True
    original = take.with_missing(hole)  # marker 0 never observed
    mask = Scenario("protocol", "N=41", 41, 1.0).mask(original, 0)
    assert not mask[:, 0].any() and mask[:, 1:].all()


@pytest.mark.slow
def test_evaluate_command_writes_the_report(model_dir, tmp_path, capsys):
    report = tmp_path / "report"
    args = [
        "evaluate",
        str(SAMPLES / "85_02.c3d"),
        str(SAMPLES / "cmu_dribble_shoot_basketball.c3d"),
        "--model",
        str(model_dir),
        "--missing",
        "5,10",
        "--seeds",
        "0",
        "--report",
        str(report),
    ]
    assert main(args) == 0
    results = json.loads((report / "results.json").read_text())
    methods = {"adaptive", "liu2006", "global-pca", "trial-pca", "kalman", "spline", "linear"}
    assert set(results["scenarios"]["protocol"]) == {"N=5", "N=10"}
    for group in ("protocol", "S1", "S2", "long", "single", "short"):
        for cell in results["scenarios"][group].values():
            assert set(cell) == methods
            # NaN only where a method filled nothing (a 10 s gap covers these short takes)
            assert all(np.isfinite(v["rmse_mm"]) or v["filled_share"] == 0 for v in cell.values())
            assert np.isfinite(cell["liu2006"]["rmse_mm"])
    assert {"noisy", "jump", "sparse"} <= set(results["scenarios"])
    jump = results["scenarios"]["jump"]["N=5 1 m jump"]["liu2006"]
    assert jump["max_error_mm"] >= jump["rmse_mm"] > 0 and set(jump["seen"]) == set(jump["never_seen"])
    assert set(results["stage_ms_per_frame"]) == {"N=5", "N=10"}
    text = (report / "report.md").read_text()
    assert "## Seen and never-seen markers" in text and "## Largest error of a filled sample (mm)" in text
    assert text.index("| method |") < text.index("![") < text.index("## Protocol")
    matched = text[text.index("## adaptive against each method on the samples both fill") :]
    assert "| trial-pca | " in matched and "| kalman | " in matched
    for png in ("rmse_vs_missing.png", "per_frame_error.png", "trajectory.png"):
        assert (report / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "report.md" in capsys.readouterr().out
