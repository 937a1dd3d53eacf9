"""The 95 % radius of a filled sample (``adaptive.radius``): calibrated apart from the std, carried
wherever the std goes (Parquet, fill.json, pyfunc, ``--max-r95-mm``) and scored by ``evaluate``."""

import json

import numpy as np
import pytest

from mocap_core import CMU41, read_take
from mocap_core.adaptive import AdaptiveFiller
from mocap_core.adaptive.ensemble import N_BINS
from mocap_core.adaptive.radius import CHI3_95, conformal_quantile, radius_factors
from mocap_core.evaluation.protocol import window_gaps
from mocap_core.fillers.registry import build_filler
from mocap_fill.cli import main
from mocap_fill.commands import fill_settings
from tests.conftest import SAMPLES


@pytest.fixture(scope="module")
def gapped_85_02():
    take = read_take(SAMPLES / "85_02.c3d", CMU41)
    removed = window_gaps(take.n_frames, take.n_markers, 10, round(take.frame_rate), 0) & take.observed
    return take, take.with_missing(removed), removed


@pytest.fixture(scope="module")
def filled_85_02(liu_model_small, gapped_85_02):
    return AdaptiveFiller(prior_model=liu_model_small).fit().fill(gapped_85_02[1])


def test_the_conformal_quantile_takes_the_rank_of_n_plus_one():
    scores = np.arange(1.0, 101.0)  # 1..100: the ceil(101 * 0.95) = 96th smallest
    assert conformal_quantile(scores) == 96.0
    assert conformal_quantile(np.arange(1.0, 11.0)) == 10.0  # too few for 95 %: the largest
    assert np.isnan(conformal_quantile(np.array([np.nan])))
    # the correction counts units (validation gaps), not samples: 50 gaps, ceil(100 * 0.95 * 51 / 50)
    assert conformal_quantile(scores, units=50) == 97.0
    assert conformal_quantile(scores, units=19) == 100.0


def test_a_bin_with_few_gaps_takes_the_pooled_factor():
    rng = np.random.default_rng(0)
    scores = np.abs(rng.standard_normal(4000)) * 2.0
    bins = np.repeat([0, 1], 2000)
    gaps = np.concatenate([np.arange(2000) // 10, np.zeros(2000, dtype=int)])  # bin 1: one gap only
    scores[bins == 0] *= 2.0
    factors = radius_factors(scores, bins, gaps)
    assert factors.shape == (N_BINS,)
    assert factors[0] == conformal_quantile(scores[bins == 0], units=200)
    assert factors[1] == conformal_quantile(scores, units=200) == factors[5]
    assert (radius_factors(np.full(3, np.nan), np.zeros(3, int), None) == CHI3_95).all()


def test_r95_is_given_exactly_for_filled_samples_and_covers_the_held_out_errors(gapped_85_02, filled_85_02):
    """85_02 (subject 85, unseen by the model of subject 02), N = 10: 3-D errors within r95 92.5 %,
    per-axis errors within one std 68.2 %."""
    take, _, removed = gapped_85_02
    result = filled_85_02
    r95, std, filled = result.r95_mm, result.std_mm, result.filled
    assert np.isfinite(r95[filled]).all() and np.isnan(r95[~filled]).all()
    assert (r95[filled] > std[filled]).all()
    use = removed & filled
    distance = np.linalg.norm(result.take.positions[use] - take.positions[use], axis=1)
    assert 0.85 < np.mean(distance <= r95[use]) < 0.99
    # heavier tails than a Gaussian's: the radius is wider than the Gaussian's 2.8 std on the whole
    assert np.median(r95[use] / std[use]) > CHI3_95


def test_max_r95_leaves_the_wide_samples_missing(liu_model_small, gapped_85_02, filled_85_02):
    limit = float(np.median(filled_85_02.r95_mm[filled_85_02.filled]))
    capped = AdaptiveFiller(prior_model=liu_model_small, max_r95_mm=limit).fit().fill(gapped_85_02[1])
    assert 0 < capped.n_filled < filled_85_02.n_filled
    assert (capped.r95_mm[capped.filled] <= limit).all()
    kept = capped.filled
    np.testing.assert_array_equal(capped.take.positions[kept], filled_85_02.take.positions[kept])


def test_methods_without_uncertainty_refuse_max_r95():
    assert fill_settings("adaptive", [], None, 30.0)["max_r95_mm"] == 30.0
    with pytest.raises(ValueError, match="--max-r95-mm: method spline gives no uncertainty"):
        fill_settings("spline", [], None, 30.0)


def test_parquet_and_fill_json_carry_r95(model_dir, tmp_path):
    import pyarrow.parquet as pq

    from mocap_core.io.c3d import write_filled_c3d

    take = read_take(SAMPLES / "85_02.c3d", CMU41)
    removed = np.zeros(take.observed.shape, dtype=bool)
    removed[200:440, CMU41.index("LWRA")] = True
    path = tmp_path / "in" / "85_02.c3d"
    path.parent.mkdir()
    write_filled_c3d(SAMPLES / "85_02.c3d", take.with_missing(removed), path)
    out = tmp_path / "out"
    assert main(["fill", str(path), "--out", str(out), "--model", str(model_dir), "--format", "parquet"]) == 0
    table = pq.read_table(out / "85_02.parquet")
    filled = np.asarray(table["filled"])
    r95 = table["r95_mm"].to_numpy(zero_copy_only=False)
    std = table["std_mm"].to_numpy(zero_copy_only=False)
    assert filled.sum() == removed.sum() and np.isnan(r95[~filled]).all()
    assert (r95[filled] > std[filled]).all()
    report = json.loads((out / "85_02.fill.json").read_text())
    (gap,) = [g for g in report["gap_list"] if g["marker"] == "LWRA"]
    assert gap["r95_mm_mean"] == round(float(r95[filled].mean()), 2)
    assert gap["r95_mm_max"] == report["r95_mm_max"] == round(float(r95[filled].max()), 2)


@pytest.mark.slow
def test_pyfunc_output_has_r95(liu_model_small, gapped_85_02):
    pytest.importorskip("mlflow")
    from pipelines.pyfunc_model import filled_frame

    _, gapped, _ = gapped_85_02
    result = build_filler("adaptive", liu_model_small).fill(gapped)
    frame = filled_frame(np.arange(gapped.n_frames) + 1, result)
    r95 = frame["r95_mm"].astype(float).to_numpy()
    assert np.isfinite(r95[frame["filled"].to_numpy()]).all()
    assert frame["r95_mm"][~frame["filled"]].isna().all()


@pytest.mark.slow
def test_evaluate_reports_the_coverage_of_std_and_r95(model_dir, tmp_path):
    report = tmp_path / "report"
    args = ["evaluate", str(SAMPLES / "85_02.c3d"), "--model", str(model_dir), "--methods", "adaptive,spline"]
    args += ["--missing", "10", "--seeds", "0", "--scenarios", "protocol", "--report", str(report)]
    assert main(args) == 0
    results = json.loads((report / "results.json").read_text())
    cells = results["scenarios"]["protocol"]["N=10"]
    coverage = cells["adaptive"]["coverage"]
    assert "coverage" not in cells["spline"]
    assert coverage["within_1_std_axis"] == cells["adaptive"]["calibration"]["within_1_std"]
    assert 0.85 < coverage["within_r95_3d"] < 0.99 and coverage["samples"] > 1000
    text = (report / "report.md").read_text()
    assert "## Coverage of adaptive's uncertainty" in text
    assert f"| protocol/N=10 | {100 * coverage['within_1_std_axis']:.1f} | " in text
