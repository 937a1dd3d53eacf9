"""The one parameter channel: the same checks for the CLI, the registry and the flows."""

import json
import subprocess
import sys

import numpy as np
import pytest

from mocap_core import CMU41, read_take
from mocap_core.fillers.parameters import coerce_params, parse_assignments, parse_int_list
from mocap_core.fillers.registry import FILLERS, MODEL_METHODS, build_filler, check_settings, fill_time_defaults
from mocap_fill.cli import main
from tests.conftest import ROOT, SAMPLES


def test_registry_is_built_from_the_fillers_method_names():
    assert all(cls.method == name for name, cls in FILLERS.items())
    assert {"adaptive", "liu2006", "global-pca"} <= set(MODEL_METHODS)
    assert "trial-pca" not in MODEL_METHODS and "spline" not in MODEL_METHODS


def test_fill_time_settings_are_typed_and_checked():
    assert check_settings("adaptive", {"prior_frames": "500", "max_std_mm": "none"}) == {
        "prior_frames": 500.0,
        "max_std_mm": None,
    }
    assert check_settings("liu2006", {"history": "12"}) == {"history": 12}
    with pytest.raises(ValueError, match=r"liu2006: unknown setting\(s\) n_trees; accepted: history"):
        check_settings("liu2006", {"n_trees": "3"})  # a training hyper-parameter, frozen in the model
    with pytest.raises(ValueError, match="adaptive: n_em_iterations='many': expected an integer"):
        check_settings("adaptive", {"n_em_iterations": "many"})
    with pytest.raises(ValueError, match="expected true or false"):
        check_settings("adaptive", {"border_correction": "maybe"})
    assert "prior_model" not in fill_time_defaults("adaptive")
    # a named choice passes as a name (as MLflow's params do); the filler refuses a wrong one
    assert check_settings("adaptive", {"calibration": " in-sample "}) == {"calibration": "in-sample"}
    with pytest.raises(ValueError, match="expected a name"):
        check_settings("adaptive", {"calibration": ""})


def test_parsers():
    assert parse_assignments(["a=1", " b = x "]) == {"a": "1", "b": "x"}
    with pytest.raises(ValueError, match="given twice"):
        parse_assignments(["a=1", "a=2"])
    with pytest.raises(ValueError, match="expected KEY=VALUE"):
        parse_assignments(["a"])
    assert parse_int_list("5, 10,") == [5, 10]
    with pytest.raises(ValueError, match="not a comma-separated list"):
        parse_int_list("5,x")
    assert coerce_params("m", {"k": 1.0}, {"k": 3}) == {"k": 3.0}  # JSON ints are numbers too


def test_fill_time_settings_reach_a_trained_model(liu_model_small, sample_takes):
    take = sample_takes["85_02.c3d"]
    removed = np.zeros(take.observed.shape, dtype=bool)
    removed[100:300, :8] = True
    gapped = take.with_missing(removed & take.observed)
    strict = build_filler("liu2006", liu_model_small, {"history": "3", "min_observed_markers": "40"})
    assert strict.history == 3 and liu_model_small.history == 20  # the loaded model is not changed
    assert liu_model_small.fill(gapped).n_unfilled == 0
    assert strict.fill(gapped).n_unfilled == int((removed & take.observed).sum())  # 33 seen < 40 needed


def test_cli_train_refuses_disagreeing_seeds(tmp_path, capsys):
    code = main(["train", str(SAMPLES / "02_05.c3d"), "--out", str(tmp_path), "--seed", "1", "--param", "seed=2"])
    assert code == 1
    assert "--seed 1 and --param seed=2 disagree" in capsys.readouterr().err
    assert not (tmp_path / "model.json").exists()


def test_cli_fill_refuses_max_std_for_a_method_without_uncertainty(tmp_path, capsys):
    code = main(["fill", str(SAMPLES / "85_02.c3d"), "--out", str(tmp_path), "--method", "spline", "--max-std-mm", "5"])
    assert code == 1
    assert "--max-std-mm: method spline gives no uncertainty" in capsys.readouterr().err


def test_cli_fill_records_the_settings_it_ran_with(tmp_path):
    out = tmp_path / "out"
    take = read_take(SAMPLES / "85_02.c3d", CMU41)
    assert (
        main(
            [
                "fill",
                str(SAMPLES / "85_02.c3d"),
                "--out",
                str(out),
                "--method",
                "trial-pca",
                "--set",
                "min_observed_markers=6",
            ]
        )
        == 0
    )
    report = json.loads((out / "85_02.fill.json").read_text())
    assert report["method"] == "trial-pca"
    assert report["settings"]["min_observed_markers"] == 6
    assert set(report["settings"]) == set(fill_time_defaults("trial-pca"))
    assert take.n_frames > 0


def test_core_imports_without_orchestration_packages():
    """mocap_core stands alone: importing it (and filling) pulls in no Prefect, MLflow or Dask."""
    code = (
        "import sys, mocap_core, mocap_core.evaluation.runner, mocap_core.fillers.registry;"
        "bad = [m for m in sys.modules if m.split('.')[0] in ('prefect', 'mlflow', 'dask', 'distributed', "
        "'pipelines', 'mocap_fill')]; print(bad); sys.exit(1 if bad else 0)"
    )
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert done.returncode == 0, done.stdout + done.stderr


def test_no_source_file_over_300_lines():
    long = [
        (str(p.relative_to(ROOT)), n)
        for folder in ("mocap_core", "mocap_fill", "pipelines")
        for p in (ROOT / folder).rglob("*.py")
        if (n := len(p.read_text().splitlines())) > 300
    ]
    assert not long, long
