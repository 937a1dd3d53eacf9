import json

import numpy as np
import pytest

from mocap_core.evaluation.protocol import window_gaps
from mocap_core.io import model_store
from mocap_core.io.model_store import ModelFileError, load_model, save_model


def _sha(path):
    import hashlib

    return hashlib.sha256(path.read_bytes()).hexdigest()


def _rewrite_meta(directory, change):
    """Edit model.json as a careful forger would: content checksum recomputed."""
    path = directory / "model.json"
    meta = json.loads(path.read_text())
    change(meta)
    meta["content_sha256"] = model_store._content_sha256(meta)
    path.write_text(json.dumps(meta))


def _rewrite_array(directory, name, value):
    arrays = directory / "arrays.npz"
    with np.load(arrays) as data:
        content = dict(data)
    content[name] = value(content[name])
    with open(arrays, "wb") as handle:
        np.savez(handle, **content)
    _rewrite_meta(directory, lambda meta: meta["files"].update({"arrays.npz": _sha(arrays)}))


def test_save_load_round_trip_fills_the_same(tmp_path, liu_model_small, sample_takes):
    save_model(liu_model_small, tmp_path / "m")
    loaded = load_model(tmp_path / "m")
    meta = json.loads((tmp_path / "m" / "model.json").read_text())
    assert meta["training_files"][0]["sha256"] == sample_takes["02_05.c3d"].sha256
    assert meta["hyper_parameters"]["n_local_components"] == 15
    take = sample_takes["85_02.c3d"]
    gapped = take.with_missing(window_gaps(take.n_frames, take.n_markers, 8, 120, 1))
    np.testing.assert_array_equal(loaded.fill(gapped).take.positions, liu_model_small.fill(gapped).take.positions)


def test_other_format_version_is_refused(tmp_path, liu_model_small):
    save_model(liu_model_small, tmp_path / "m")
    meta_path = tmp_path / "m" / "model.json"
    meta = json.loads(meta_path.read_text())
    meta["format_version"] = 99
    meta_path.write_text(json.dumps(meta))
    with pytest.raises(ModelFileError, match="format version 99"):
        load_model(tmp_path / "m")


def test_changed_arrays_are_refused(tmp_path, liu_model_small):
    save_model(liu_model_small, tmp_path / "m")
    arrays = tmp_path / "m" / "arrays.npz"
    arrays.write_bytes(arrays.read_bytes()[:-100])
    with pytest.raises(ModelFileError, match="checksum does not match"):
        load_model(tmp_path / "m")


def test_pickled_arrays_are_never_loaded(tmp_path, liu_model_small):
    """An npz carrying a pickled object (which could run code) fails even with a valid checksum."""
    save_model(liu_model_small, tmp_path / "m")
    arrays = tmp_path / "m" / "arrays.npz"
    with np.load(arrays) as data:
        content = dict(data)
    content["template"] = np.array([{"payload": "object"}], dtype=object)
    with open(arrays, "wb") as handle:
        np.savez(handle, **content)
    _rewrite_meta(tmp_path / "m", lambda meta: meta["files"].update({"arrays.npz": _sha(arrays)}))
    with pytest.raises(ModelFileError, match=r"member 'template' cannot be read without pickle"):
        load_model(tmp_path / "m")


def test_not_a_model_directory(tmp_path):
    with pytest.raises(ModelFileError, match="not a model directory"):
        load_model(tmp_path)


def test_edited_metadata_is_refused(tmp_path, liu_model_small):
    """Swapping two labels in model.json would move every estimate to the wrong marker."""
    save_model(liu_model_small, tmp_path / "m")
    path = tmp_path / "m" / "model.json"
    meta = json.loads(path.read_text())
    labels = meta["marker_set"]["labels"]
    labels[0], labels[1] = labels[1], labels[0]
    path.write_text(json.dumps(meta))
    with pytest.raises(ModelFileError, match=r"model.json: content checksum does not match"):
        load_model(tmp_path / "m")


def test_non_finite_prior_is_refused_naming_the_model(tmp_path, liu_model_small):
    save_model(liu_model_small, tmp_path / "m")
    _rewrite_array(tmp_path / "m", "pose_covariance", lambda c: np.where(np.eye(len(c), dtype=bool), np.nan, c))
    with pytest.raises(ModelFileError, match=rf"^{tmp_path / 'm'}: .*non-finite"):
        load_model(tmp_path / "m")


def test_badly_shaped_arrays_are_refused(tmp_path, liu_model_small):
    save_model(liu_model_small, tmp_path / "m")
    _rewrite_array(tmp_path / "m", "global_components", lambda c: c[:, :-3])
    with pytest.raises(ModelFileError, match=rf"^{tmp_path / 'm'}: .*global model does not match the marker set"):
        load_model(tmp_path / "m")


def test_bad_hyper_parameter_type_is_refused_naming_the_model(tmp_path, liu_model_small):
    save_model(liu_model_small, tmp_path / "m")
    _rewrite_meta(tmp_path / "m", lambda meta: meta["hyper_parameters"].update({"history": "twenty"}))
    with pytest.raises(ModelFileError, match=r"model.json: liu2006 hyper-parameters: history='twenty'"):
        load_model(tmp_path / "m")


def test_oversized_arrays_are_refused_before_loading(tmp_path, liu_model_small, monkeypatch):
    save_model(liu_model_small, tmp_path / "m")
    size = (tmp_path / "m" / "arrays.npz").stat().st_size
    monkeypatch.setattr(model_store, "MAX_ARRAYS_BYTES", size + 10)  # the file fits, its contents do not
    with pytest.raises(ModelFileError, match=r"declares \d+ bytes of arrays, too large"):
        load_model(tmp_path / "m")
    monkeypatch.setattr(model_store, "MAX_ARRAYS_BYTES", size - 1)
    with pytest.raises(ModelFileError, match="too large for a model"):
        load_model(tmp_path / "m")


def test_written_files_honour_the_umask(tmp_path, liu_model_small):
    import os
    import stat

    old = os.umask(0o022)
    try:
        save_model(liu_model_small, tmp_path / "m")
    finally:
        os.umask(old)
    for name in ("model.json", "arrays.npz"):
        assert stat.S_IMODE((tmp_path / "m" / name).stat().st_mode) == 0o644, name


def test_the_store_imports_no_filler():
    """Each filler reads and writes its own arrays; the store finds it by method name at call time."""
    import ast
    from pathlib import Path

    tree = ast.parse(Path(model_store.__file__).read_text())
    top_level = [node.module for node in tree.body if isinstance(node, ast.ImportFrom)]
    fillers = [m for m in top_level if m.startswith("mocap_core.fillers") and m != "mocap_core.fillers.parameters"]
    assert fillers == []
    assert any(m == "mocap_core.io.files" for m in top_level)  # the walk sees the store's imports


def test_only_fitted_trained_fillers_are_saved(tmp_path, liu_model_small):
    from sklearn.exceptions import NotFittedError

    from mocap_core import LiuMcMillanFiller
    from mocap_core.adaptive import AdaptiveFiller

    with pytest.raises(NotFittedError):
        save_model(LiuMcMillanFiller(), tmp_path / "m")
    with pytest.raises(ValueError, match="unknown model method 'adaptive'"):
        save_model(AdaptiveFiller(prior_model=liu_model_small), tmp_path / "m")
    assert not (tmp_path / "m").exists()


def test_global_pca_model_round_trip(tmp_path, liu_model_small, sample_takes):
    model = liu_model_small.as_global_pca()
    save_model(model, tmp_path / "m")
    loaded = load_model(tmp_path / "m")
    assert type(loaded).__name__ == "GlobalPCAFiller" and set(loaded.to_arrays()) == set(model.to_arrays())
    take = sample_takes["85_02.c3d"]
    gapped = take.with_missing(window_gaps(take.n_frames, take.n_markers, 8, 120, 2) & take.observed)
    np.testing.assert_array_equal(loaded.fill(gapped).take.positions, model.fill(gapped).take.positions)
