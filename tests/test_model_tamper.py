"""Model directories edited with both checksums recomputed, as a forger would: every edit that
no training can produce is refused in one line naming the directory, and an unedited copy
loads and fills exactly as the model it was saved from."""

from __future__ import annotations

import hashlib
import json
import re
import shutil

import numpy as np
import pytest

from mocap_core.evaluation.protocol import window_gaps
from mocap_core.io import model_store
from mocap_core.io.model_store import ModelFileError, load_model, save_model


def edit_metadata(directory, change) -> None:
    """Apply ``change`` to model.json's dict and recompute its content checksum."""
    path = directory / "model.json"
    meta = json.loads(path.read_text())
    change(meta)
    meta["content_sha256"] = model_store._content_sha256(meta)
    path.write_text(json.dumps(meta))


def edit_arrays(directory, change) -> None:
    """Apply ``change`` to the dict of arrays, rewrite the npz and recompute both checksums."""
    path = directory / "arrays.npz"
    with np.load(path) as data:
        arrays = dict(data)
    change(arrays)
    with open(path, "wb") as handle:
        np.savez(handle, **arrays)
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    edit_metadata(directory, lambda meta: meta["files"].update({"arrays.npz": digest}))


def _param(key, value):
    return lambda meta: meta["hyper_parameters"].update({key: value})


def _labels(change):
    return lambda meta: change(meta["marker_set"]["labels"])


def _swap(labels):
    labels[0], labels[1] = labels[1], labels[0]


def _array(name, change):
    def apply(arrays):
        arrays[name] = change(arrays[name].copy())

    return apply


def _at(index, value):
    def change(a):
        a[index] = value
        return a

    return change


def _one_more_component(components):
    """An orthonormal row added to the local model: 16 components where training keeps 15."""
    q = np.linalg.qr(np.vstack([components, np.random.default_rng(0).normal(size=components.shape[1])]).T)[0]
    return np.vstack([components, q[:, -1]])


def _first_listed_triple(arrays):
    return np.argwhere((arrays["placement_refs"] >= 0).all(axis=2))[0]


def _inf_spread(arrays):
    arrays["placement_spread"][tuple(_first_listed_triple(arrays))] = np.inf


def _self_placed(arrays):
    marker, triple = _first_listed_triple(arrays)
    arrays["placement_refs"][marker, triple, 0] = marker


def _as_global_pca(meta):
    """The metadata of a global-pca model, over arrays that also hold the local models and forest."""
    params = meta["hyper_parameters"]
    meta.update(method="global-pca", summary={"global_components": meta["summary"]["global_components"]})
    meta["hyper_parameters"] = {k: params[k] for k in ("global_variance", "min_observed_markers")}


def _into_next_tree(arrays):
    """The first tree's root split into the next trees' roots (each tree of this model is a leaf)."""
    arrays["forest_left"][0], arrays["forest_right"][0] = arrays["forest_roots"][1:3]


def _without_c7(arrays):
    index = arrays["template_index"]
    arrays["template_index"] = np.where(index == 4, 5, index)  # C7 -> T10, which is not in it


# name -> (edit of model.json or of the arrays, what the refusal says)
META_TAMPERS = {
    "swapped labels": (_labels(_swap), "differ from the built-in cmu41 set"),
    "renamed label": (_labels(lambda x: x.__setitem__(5, "T11")), "differ from the built-in cmu41 set"),
    "label added": (_labels(lambda x: x.append("XTRA")), "differ from the built-in cmu41 set"),
    "duplicate label": (_labels(lambda x: x.__setitem__(1, x[0])), "duplicate labels"),
    "history = 1e9": (_param("history", 1e9), r"history=1000000000 must be an integer in \[0, 10000\]"),
    "n_local_components = -5": (_param("n_local_components", -5), "n_local_components=-5 must be"),
    "global_variance = 2": (_param("global_variance", 2.0), "global_variance=2.0 must be"),
    "global_variance = NaN": (_param("global_variance", float("nan")), "global_variance=nan must be"),
    "min_observed_markers = 0": (_param("min_observed_markers", 0), "min_observed_markers=0 must be"),
    "seed = -1": (_param("seed", -1), "seed=-1 must be"),
    "history = true": (_param("history", True), "history=True: expected a number"),
    "unknown hyper-parameter": (_param("depth", 3), "unknown setting"),
    "unknown metadata key": (lambda meta: meta.update(loader="x"), "unknown key"),
    "method global-pca over liu2006 arrays": (_as_global_pca, "no global-pca model has: forest_classes"),
    "unknown method": (lambda meta: meta.update(method="pickle"), "unknown model method 'pickle'"),
    "n_training_frames + 1": (lambda meta: meta.update(n_training_frames=meta["n_training_frames"] + 1), "sum to"),
    "n_training_frames = 5": (lambda meta: meta.update(n_training_frames=5), "n_training_frames must be"),
    "summary lies": (lambda meta: meta["summary"].update(local_models=3), "summary"),
    "training file sha256 not hex": (lambda meta: meta["training_files"][0].update(sha256="abc"), "invalid sha256"),
    "files names a second file": (lambda meta: meta["files"].update({"x.py": "0" * 64}), "files must name"),
}
ARRAY_TAMPERS = {
    "negative-definite pose covariance": (_array("pose_covariance", lambda c: -c), "not positive definite"),
    "asymmetric pose covariance": (_array("pose_covariance", _at((0, 1), 100.0)), "not symmetric"),
    "pose covariance of another shape": (_array("pose_covariance", lambda c: c[:-3, :-3]), "pose_covariance is shaped"),
    "NaN forest threshold": (_array("forest_threshold", _at(0, np.nan)), "thresholds are not finite"),
    "forest threshold 1e300": (_array("forest_threshold", _at(0, 1e300)), "thresholds are not finite within"),
    "NaN forest leaf value": (_array("forest_leaf_value", _at((0, 0), np.nan)), "not class fractions"),
    "forest leaf values doubled": (_array("forest_leaf_value", lambda v: 2 * v), "not class fractions"),
    "forest feature beyond the poses": (_array("forest_feature", _at(0, 500)), "features outside"),
    "forest node with one child": (_array("forest_left", _at(0, 1)), "one child"),
    "forest child in another tree": (_into_next_tree, "link a node to another tree"),
    "forest tree dropped": (_array("forest_roots", lambda r: r[:-1]), "n_trees"),
    "forest class of no local model": (_array("forest_classes", lambda c: c + 5), "not match the local models"),
    "infinite placement spread": (_inf_spread, "placement_spread of the listed triples holds non-finite"),
    "marker placed by itself": (_self_placed, "by itself"),
    "placement 1e6 mm away": (_array("placement_local", _at((0, 0, 0), 1e6)), "placement_local holds values beyond"),
    "infinite per-take placement": (_array("placement_take_local", _at((0, 0, 0, 0), np.inf)), "infinite"),
    "template of 1e300": (_array("template", lambda t: np.full_like(t, 1e300)), "template holds values beyond"),
    "template without C7": (_without_c7, "lacks a body-frame marker"),
    "pose mean 100 m away": (_array("pose_mean", lambda m: m + 1e5), "pose_mean holds values beyond"),
    "NaN global mean": (_array("global_mean", _at(0, np.nan)), "global model holds non-finite"),
    "global components doubled": (_array("global_components", lambda c: 2 * c), "not orthonormal"),
    "local components with 0 rows": (_array("local0_components", lambda c: c[:0]), "local model 0 has 0 components"),
    "16 local components": (_array("local0_components", _one_more_component), "has 16 components, expected 1 to 15"),
    "segment cluster with a gap": (_array("segment_cluster", lambda c: c + 1), "without a gap"),
    "segment lengths as floats": (_array("segment_lengths", lambda s: s.astype(float)), "not stored as integers"),
    "extra npz member": (lambda arrays: arrays.update(payload=np.zeros(3)), "member.s. no liu2006 model has: payload"),
    "missing npz member": (lambda arrays: arrays.pop("forest_roots"), "has no member 'forest_roots'"),
    "object array member": (
        _array("template", lambda t: np.array([{"payload": 1}], dtype=object)),
        "cannot be read without pickle",
    ),
}


@pytest.fixture(scope="module")
def saved_model(tmp_path_factory, liu_model_small):
    return save_model(liu_model_small, tmp_path_factory.mktemp("tamper") / "model")


def _copy(saved_model, tmp_path):
    return shutil.copytree(saved_model, tmp_path / "model")


def _assert_refused(directory, expected):
    with pytest.raises(ModelFileError) as caught:
        load_model(directory)
    message = str(caught.value)
    assert "\n" not in message
    assert message.startswith(str(directory)), message
    assert re.search(expected, message), message


@pytest.mark.parametrize("name", META_TAMPERS)
def test_edited_metadata_is_refused_in_one_line(name, saved_model, tmp_path):
    change, expected = META_TAMPERS[name]
    directory = _copy(saved_model, tmp_path)
    edit_metadata(directory, change)
    _assert_refused(directory, expected)


@pytest.mark.parametrize("name", ARRAY_TAMPERS)
def test_edited_arrays_are_refused_in_one_line(name, saved_model, tmp_path):
    change, expected = ARRAY_TAMPERS[name]
    directory = _copy(saved_model, tmp_path)
    edit_arrays(directory, change)
    _assert_refused(directory, expected)


def test_rewritten_but_unedited_model_loads_and_fills_identically(saved_model, tmp_path, liu_model_small, sample_takes):
    directory = _copy(saved_model, tmp_path)
    edit_arrays(directory, lambda arrays: None)  # rewritten uncompressed, checksums recomputed
    loaded = load_model(directory)
    saved, back = liu_model_small.to_arrays(), loaded.to_arrays()
    assert saved.keys() == back.keys()
    for key in saved:
        np.testing.assert_array_equal(back[key], saved[key], err_msg=key)
    take = sample_takes["85_02.c3d"]
    gapped = take.with_missing(window_gaps(take.n_frames, take.n_markers, 8, 120, 1) & take.observed)
    np.testing.assert_array_equal(loaded.fill(gapped).take.positions, liu_model_small.fill(gapped).take.positions)
