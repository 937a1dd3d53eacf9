import numpy as np
import pytest

from mocap_core import CMU41, read_take
from mocap_core.methods import build_methods
from mocap_fill.cli import main
from tests.conftest import SAMPLES, SHARED


@pytest.fixture(scope="module")
def gapped_file(tmp_path_factory):
    """85_02 with a 2-second gap of the left wrist, written as a real C3D."""
    from mocap_core.io.c3d import write_filled_c3d

    take = read_take(SAMPLES / "85_02.c3d", CMU41)
    removed = np.zeros(take.observed.shape, dtype=bool)
    removed[200:440, CMU41.index("LWRA")] = True
    removed[:90, CMU41.index("RKNE")] = True  # a gap at the start of the take
    path = tmp_path_factory.mktemp("gapped") / "85_02.c3d"
    write_filled_c3d(SAMPLES / "85_02.c3d", take.with_missing(removed), path)
    return path, take, removed


@pytest.mark.parametrize("method", ["adaptive", "liu2006", "global-pca", "trial-pca", "linear", "spline"])
def test_fill_writes_c3d_with_the_gaps_filled(method, model_dir, gapped_file, tmp_path, capsys):
    path, _, removed = gapped_file
    before = path.read_bytes()
    args = ["fill", str(path), "--out", str(tmp_path), "--method", method, "--model", str(model_dir)]
    assert main(args) == 0
    assert path.read_bytes() == before  # the input is never modified
    out = read_take(tmp_path / "85_02.c3d", CMU41)
    assert out.observed.all()
    assert f"filled {removed.sum()} samples, 0 left missing" in capsys.readouterr().out
    # The file holds what the library computes in-process (to C3D's float32 precision).
    filler = build_methods([method], str(model_dir))[0][method]
    expected = filler.fill(read_take(path, CMU41)).take.positions
    np.testing.assert_allclose(out.positions, expected, atol=0.05)


def test_trc_columns_are_the_same_for_every_method(model_dir, gapped_file, tmp_path):
    path, _, _ = gapped_file
    headers = {}
    for method in ("adaptive", "spline"):
        out = tmp_path / method
        args = ["fill", str(path), "--out", str(out), "--method", method, "--format", "trc"]
        assert main(args + (["--model", str(model_dir)] if method == "adaptive" else [])) == 0
        headers[method] = (out / "85_02.trc").read_text().splitlines()[3]
    assert headers["adaptive"] == headers["spline"]


def test_fill_trc_output(model_dir, gapped_file, tmp_path):
    path, truth, _ = gapped_file
    assert main(["fill", str(path), "--out", str(tmp_path), "--model", str(model_dir), "--format", "trc"]) == 0
    lines = (tmp_path / "85_02.trc").read_text().splitlines()
    assert lines[0].startswith("PathFileType\t4\t(X/Y/Z)")
    assert lines[2].split("\t")[2:4] == [str(truth.n_frames), "41"]
    from mocap_core.io.c3d import marker_labels

    assert lines[3].split("\t")[2] == marker_labels(path)[0]  # the file's own column order
    first = lines[6].split("\t")
    assert first[0] == "1" and len(first) == 2 + 3 * 41


def test_fill_refuses_to_overwrite_its_input(model_dir, gapped_file, capsys):
    path, _, _ = gapped_file
    before = path.read_bytes()
    assert main(["fill", str(path), "--out", str(path.parent), "--model", str(model_dir)]) == 1
    assert "refusing to write over the input" in capsys.readouterr().err
    assert path.read_bytes() == before
    assert [p.name for p in path.parent.iterdir()] == [path.name]  # no lock file left beside the input


def test_errors_are_one_line_with_nonzero_exit(tmp_path, capsys):
    assert main(["fill", str(SAMPLES / "85_02.c3d"), "--out", str(tmp_path), "--model", str(tmp_path)]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("mocap-fill: error:") and "not a model directory" in err and "\n" not in err
    assert main(["info", str(tmp_path / "nothing.c3d")]) == 1
    assert "no such file" in capsys.readouterr().err


def test_info_lists_gaps_and_ignored_points(gapped_file, capsys):
    path, _, _ = gapped_file
    assert main(["info", str(path), "--marker-set", "cmu41"]) == 0
    out = capsys.readouterr().out
    assert "frames: 810  rate: 120 Hz" in out
    lwra = next(line for line in out.splitlines() if line.strip().startswith("LWRA"))
    assert lwra.split()[1:3] == ["1", "240"]


def test_fill_parquet_and_gap_report(model_dir, gapped_file, tmp_path):
    import json

    import pyarrow.parquet as pq

    path, truth, removed = gapped_file
    assert main(["fill", str(path), "--out", str(tmp_path), "--model", str(model_dir), "--format", "parquet"]) == 0
    table = pq.read_table(tmp_path / "85_02.parquet")
    assert table.num_rows == truth.n_frames * truth.n_markers
    assert table.schema.metadata[b"source_name"] == b"85_02.c3d"
    filled = np.asarray(table["filled"])
    std = table["std_mm"].to_numpy(zero_copy_only=False)
    assert filled.sum() == removed.sum()
    assert np.isfinite(std[filled]).all() and (std[filled] > 0).all()
    assert np.isnan(std[~filled]).all()
    report = json.loads((tmp_path / "85_02.fill.json").read_text())
    gaps = {(g["marker"], g["start_frame"], g["stop_frame"]): g for g in report["gap_list"]}
    # frames are the C3D's numbers (85_02 starts at frame 1), as in the TRC and the Parquet
    assert report["first_frame"] == 1 and set(gaps) == {("LWRA", 201, 441), ("RKNE", 1, 91)}
    assert gaps[("LWRA", 201, 441)]["filled"] == 240 and gaps[("LWRA", 201, 441)]["std_mm_mean"] > 0
    assert np.asarray(table["frame"])[0] == 1 and table.schema.metadata[b"units"] == b"mm"
    above = int((std[filled] > report["uncertain_std_mm"]).sum())
    assert report["samples_uncertain"] == above == sum(g.get("uncertain", 0) for g in report["gap_list"])


def test_uncertain_samples_can_be_left_missing(model_dir, gapped_file, tmp_path, capsys):
    path, _, removed = gapped_file
    args = ["fill", str(path), "--out", str(tmp_path), "--model", str(model_dir), "--max-std-mm", "0.001"]
    assert main(args) == 0
    assert f"filled 0 samples, {removed.sum()} left missing" in capsys.readouterr().out


@pytest.mark.skipif(not (SHARED / "c3d_zoo").is_dir(), reason="../shared/data/c3d_zoo is not present")
def test_fill_refuses_a_take_of_another_marker_set(model_dir, tmp_path, capsys):
    path = SHARED / "c3d_zoo" / "btk_Eb015pi_pc_int.c3d"  # none of the 41 CMU markers
    assert main(["fill", str(path), "--out", str(tmp_path), "--model", str(model_dir)]) == 1
    assert "another set than the model's" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []  # no output, and no lock file left behind


@pytest.mark.slow
def test_same_named_inputs_never_overwrite_each_other(tmp_path, capsys):
    """Files given by name keep their name: a second with the same name is refused, not
    written over the first; a folder's takes keep their place in its tree."""
    import shutil

    first, second = tmp_path / "a" / "x.c3d", tmp_path / "b" / "x.c3d"
    for path, name in ((first, "85_02.c3d"), (second, "02_05.c3d")):
        path.parent.mkdir()
        shutil.copy(SAMPLES / name, path)
    out = tmp_path / "out"
    assert main(["fill", str(first), str(second), "--out", str(out), "--method", "linear"]) == 1
    assert f"{second}: its output {out / 'x.c3d'} is already taken by {first}" in capsys.readouterr().err
    assert read_take(out / "x.c3d", CMU41).n_frames == read_take(first, CMU41).n_frames
    mirrored = tmp_path / "mirrored"
    assert main(["fill", str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(mirrored), "--method", "linear"]) == 1
    tree = tmp_path / "tree"
    assert main(["fill", str(tmp_path), "--out", str(tree), "--method", "linear"]) == 0
    for path in (first, second):
        relative = path.relative_to(tmp_path)
        assert read_take(tree / relative, CMU41).n_frames == read_take(path, CMU41).n_frames
        assert (tree / relative.with_suffix(".fill.json")).is_file()


def test_fill_removes_parts_left_by_a_killed_run(tmp_path):
    out = tmp_path / "out"
    (out / "sub").mkdir(parents=True)
    stale = [out / ".85_02.k3j4.part.c3d", out / "sub" / ".x.abcd.part.c3d"]
    for path in stale:
        path.write_bytes(b"half a file")
    assert main(["fill", str(SAMPLES / "85_02.c3d"), "--out", str(out), "--method", "linear"]) == 0
    assert not any(p.exists() for p in stale) and (out / "85_02.c3d").is_file()


@pytest.mark.skipif(not (SHARED / "cmu41").is_dir(), reason="../shared/data/cmu41 is not present")
def test_a_file_that_crashes_the_reader_costs_only_itself(tmp_path, capsys):
    """02_01 with ANALOG:GAIN's dimension count (byte 3959) set to 0xEC crashes ezc3d when
    read in-process; the batch goes on around it."""
    data = bytearray((SHARED / "cmu41" / "02_01.c3d").read_bytes())
    assert data[3959] == 0x01
    data[3959] = 0xEC
    bad = tmp_path / "in" / "bad.c3d"
    bad.parent.mkdir()
    bad.write_bytes(bytes(data))
    good = [SAMPLES / "85_02.c3d", SAMPLES / "02_05.c3d"]
    out = tmp_path / "out"
    assert main(["fill", str(good[0]), str(bad), str(good[1]), "--out", str(out), "--method", "linear"]) == 1
    err = capsys.readouterr().err
    assert f"mocap-fill: {bad}:" in err and "1 of 3 inputs failed" in err
    assert (out / "85_02.c3d").is_file() and (out / "02_05.c3d").is_file() and not (out / "bad.c3d").exists()
    assert bad.read_bytes() == bytes(data)


def test_one_frame_base_in_every_output(tmp_path):
    """The basketball take starts at C3D frame 187: TRC, Parquet and fill.json all say so."""
    import json

    import pyarrow.parquet as pq

    source = SAMPLES / "cmu_dribble_shoot_basketball.c3d"
    take = read_take(source, CMU41)
    assert take.first_frame == 186
    removed = np.zeros(take.observed.shape, dtype=bool)
    removed[50:80, CMU41.index("LWRA")] = True
    from mocap_core.io.c3d import write_filled_c3d

    gapped = tmp_path / "take.c3d"
    write_filled_c3d(source, take.with_missing(removed & take.observed), gapped)
    for fmt in ("trc", "parquet", "c3d"):
        assert main(["fill", str(gapped), "--out", str(tmp_path / fmt), "--method", "linear", "--format", fmt]) == 0
    rows = (tmp_path / "trc" / "take.trc").read_text().splitlines()
    assert rows[2].split("\t")[6] == "187" and rows[6].split("\t")[:2] == ["187", f"{186 / 120:.6f}"]
    table = pq.read_table(tmp_path / "parquet" / "take.parquet")
    assert np.asarray(table["frame"])[0] == 187 and table.schema.metadata[b"first_frame"] == b"187"
    assert np.asarray(table["time_s"])[0] == pytest.approx(186 / 120)
    report = json.loads((tmp_path / "c3d" / "take.fill.json").read_text())
    lwra = next(g for g in report["gap_list"] if g["marker"] == "LWRA")
    assert report["first_frame"] == 187 and (lwra["start_frame"], lwra["stop_frame"]) == (237, 267)
    assert read_take(tmp_path / "c3d" / "take.c3d", CMU41).first_frame == 186


def test_markers_the_file_lacks_are_neither_filled_nor_counted(model_dir, tmp_path, capsys):
    """A copy of 85_02 whose file has five of the 41 CMU labels renamed: those five markers are
    not in the file, so nothing is filled for them and the printed counts are what is written."""
    import json
    import re

    import ezc3d
    import pyarrow.parquet as pq

    c3d = ezc3d.c3d(str(SAMPLES / "85_02.c3d"))
    labels = list(c3d["parameters"]["POINT"]["LABELS"]["value"])
    renamed = {labels[i]: f"EXTRA{i}" for i in range(5)}
    c3d["parameters"]["POINT"]["LABELS"]["value"] = [renamed.get(x, x) for x in labels]
    path = tmp_path / "partial.c3d"
    c3d.write(str(path))
    out = tmp_path / "out"
    assert main(["fill", str(path), "--out", str(out), "--model", str(model_dir), "--format", "parquet"]) == 0
    filled = int(re.search(r"filled (\d+) samples", capsys.readouterr().out).group(1))
    table = pq.read_table(out / "partial.parquet").to_pandas()
    absent = set(read_take(path, CMU41).absent_markers)
    assert absent == {x.split(":")[-1] for x in renamed} and filled == int(table["filled"].sum())
    assert not table[table["marker"].isin(absent)]["filled"].any()
    report = json.loads((out / "partial.fill.json").read_text())
    assert report["samples_filled"] == filled
    reasons = {g["marker"]: g.get("reason", "") for g in report["gap_list"]}
    assert all("absent from the file" in reasons[m] for m in absent)


@pytest.mark.skipif(not (SHARED / "gait_pig").is_dir(), reason="../shared/data/gait_pig is not present")
def test_a_take_of_another_marker_set_is_refused_even_if_labels_overlap(model_dir, tmp_path, capsys):
    """Plug-in-Gait shares 30 labels with cmu41 (LFHD, C7, LKNE, ...) but places them elsewhere."""
    path = SHARED / "gait_pig" / "HC002D06.c3d"
    assert main(["fill", str(path), "--out", str(tmp_path), "--model", str(model_dir)]) == 1
    assert "its markers are another set than the model's 'cmu41' (43% shared" in capsys.readouterr().err
