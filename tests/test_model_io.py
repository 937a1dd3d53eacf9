import json

import numpy as np
import pytest

from mocap_core.evaluation.protocol import window_gaps
from mocap_core.io.model_store import ModelFileError, load_model, save_model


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
    import hashlib

    save_model(liu_model_small, tmp_path / "m")
    arrays = tmp_path / "m" / "arrays.npz"
    with np.load(arrays) as data:
        content = dict(data)
    content["template"] = np.array([{"payload": "object"}], dtype=object)
    with open(arrays, "wb") as handle:
        np.savez(handle, **content)
    meta_path = tmp_path / "m" / "model.json"
    meta = json.loads(meta_path.read_text())
    meta["files"]["arrays.npz"] = hashlib.sha256(arrays.read_bytes()).hexdigest()
    meta_path.write_text(json.dumps(meta))
    with pytest.raises(ModelFileError, match="inconsistent"):
        load_model(tmp_path / "m")


def test_not_a_model_directory(tmp_path):
    with pytest.raises(ModelFileError, match="not a model directory"):
        load_model(tmp_path)
