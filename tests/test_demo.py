"""The README's first command, its core half: train on the bundled takes, fill the third with
every method, print the RMSE table with each method's filled share, write the filled take."""

import numpy as np
import pytest

from mocap_core import CMU41, read_take
from mocap_core.fillers.registry import METHODS
from mocap_fill.demo import SAMPLES, TEST_FILE, run_demo

pyc3d = pytest.importorskip("c3d")


@pytest.mark.slow
def test_demo_scores_every_method_and_writes_a_take_another_reader_opens(tmp_path, capsys):
    table = run_demo(tmp_path)
    out = capsys.readouterr().out
    assert set(table) == set(METHODS)
    for n in (5, 10):
        assert table["adaptive"][n] < 0.2 * table["spline"][n], table
    # RWRB is hidden in every window at N=10: trial-pca leaves it and says so in the table
    trial_row = next(line for line in out.splitlines() if line.startswith("trial-pca"))
    assert "%)" in trial_row, out
    written = tmp_path / f"filled_{TEST_FILE}"
    with open(written, "rb") as handle:
        reader = pyc3d.Reader(handle)
        frames = [points for _, points, _ in reader.read_frames()]
    original = read_take(SAMPLES / TEST_FILE, CMU41)
    assert len(frames) == original.n_frames
    assert read_take(written, CMU41).observed.sum() >= original.observed.sum()
    assert np.isfinite(read_take(written, CMU41).positions[original.observed]).all()
