"""Shared fixtures: the real takes in ../shared/data (tests that need them skip without it), the bundled
samples, and the models trained on them once per session."""

from __future__ import annotations

from pathlib import Path

import pytest

from mocap_core import CMU41, LiuMcMillanFiller, read_take

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"
CMU41_DIR = SHARED / "cmu41"
SAMPLES = ROOT / "mocap_fill" / "samples"
HELD_OUT = "85_02.c3d"  # subject 85; no take of subject 85 is used for training below

needs_cmu41 = pytest.mark.skipif(not CMU41_DIR.is_dir(), reason="../shared/data/cmu41 is not present")


@pytest.fixture(scope="session")
def cmu_takes():
    if not CMU41_DIR.is_dir():
        pytest.skip("../shared/data/cmu41 is not present")
    return {p.name: read_take(p, CMU41) for p in sorted(CMU41_DIR.glob("*.c3d"))}


@pytest.fixture(scope="session")
def training_takes(cmu_takes):
    return [t for name, t in cmu_takes.items() if not name.startswith("85_")]


@pytest.fixture(scope="session")
def held_out(cmu_takes):
    return cmu_takes[HELD_OUT]


@pytest.fixture(scope="session")
def liu_model(training_takes):
    return LiuMcMillanFiller(seed=0).fit(training_takes)


@pytest.fixture(scope="session")
def sample_takes():
    return {p.name: read_take(p, CMU41) for p in sorted(SAMPLES.glob("*.c3d"))}


@pytest.fixture(scope="session")
def model_dir(tmp_path_factory):
    """The one trained model of the tests that need a model but not the shared data: trained once by
    ``mocap-fill train`` on the bundled take of subject 02 (seed 0) and saved once; read only."""
    from mocap_fill.cli import main

    out = tmp_path_factory.mktemp("model")
    assert main(["train", str(SAMPLES / "02_05.c3d"), "--out", str(out), "--seed", "0"]) == 0
    return out


@pytest.fixture(scope="session")
def liu_model_small(model_dir):
    """``model_dir`` loaded: the same arrays as ``LiuMcMillanFiller(seed=0).fit`` on 02_05 (tests/test_fill.py)."""
    from mocap_core.io.model_store import load_model

    return load_model(model_dir)
