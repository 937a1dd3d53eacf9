import ezc3d
import numpy as np
import pytest

from mocap_core import CMU41, C3DError, MarkerSet, read_take, write_filled_c3d
from mocap_core.io.c3d import marker_labels
from mocap_core.markerset import canonical_label
from tests.conftest import CMU41_DIR, SAMPLES, needs_cmu41


def _raw_marker(path, label):
    """A marker's samples straight from ezc3d, found by its stripped label."""
    c3d = ezc3d.c3d(str(path))
    labels = [canonical_label(x) for x in c3d["parameters"]["POINT"]["LABELS"]["value"]]
    return c3d["data"]["points"][:3, labels.index(label)].T


def test_canonical_label_strips_subject_prefix():
    assert canonical_label("Male:LFHD") == "LFHD"
    assert canonical_label("TakeoMonday:C7 ") == "C7"
    assert canonical_label("RBAC") == "RBAC"


@needs_cmu41
def test_markers_are_matched_by_name_not_position():
    # These two takes list the markers in different orders; columns must follow the set.
    a = read_take(CMU41_DIR / "02_01.c3d", CMU41)
    b = read_take(CMU41_DIR / "HDM_bd_01-02_01_120.c3d", CMU41)
    for take, path in ((a, CMU41_DIR / "02_01.c3d"), (b, CMU41_DIR / "HDM_bd_01-02_01_120.c3d")):
        for label in ("LFHD", "C7", "RMT5"):
            np.testing.assert_array_equal(take.positions[:, CMU41.index(label)], _raw_marker(path, label))
    assert a.labels == b.labels == CMU41.labels


@needs_cmu41
def test_extra_points_are_ignored_and_listed():
    hdm = read_take(CMU41_DIR / "HDM_bd_01-02_01_120.c3d", CMU41)
    assert set(hdm.ignored_points) == {"*0", "*1", "*2"}
    cmu = read_take(CMU41_DIR / "01_01.c3d", CMU41)
    assert cmu.ignored_points == ("RBAC-1",)


@needs_cmu41
def test_missing_samples_follow_negative_residuals():
    take = read_take(CMU41_DIR / "01_01.c3d", CMU41)
    c3d = ezc3d.c3d(str(CMU41_DIR / "01_01.c3d"))
    labels = [canonical_label(x) for x in c3d["parameters"]["POINT"]["LABELS"]["value"]]
    residuals = c3d["data"]["meta_points"]["residuals"][0]
    checked = 0
    for label in CMU41.labels:
        invalid = residuals[labels.index(label)] < 0
        np.testing.assert_array_equal(~take.observed[:, CMU41.index(label)], invalid, err_msg=label)
        checked += int(invalid.any())
    assert checked > 0


def test_exact_zero_positions_are_missing(tmp_path):
    c3d = ezc3d.c3d(str(SAMPLES / "85_02.c3d"))
    labels = [canonical_label(x) for x in c3d["parameters"]["POINT"]["LABELS"]["value"]]
    points = c3d["data"]["points"]
    points[:3, labels.index("LANK"), 10:20] = 0.0
    c3d["data"]["points"] = points
    c3d.write(str(tmp_path / "zeros.c3d"))
    take = read_take(tmp_path / "zeros.c3d", CMU41)
    column = take.observed[:, CMU41.index("LANK")]
    assert not column[10:20].any() and column[:10].all() and column[20:].all()


def test_a_marker_the_file_lacks_is_missing_everywhere():
    extended = MarkerSet("cmu41+extra", (*CMU41.labels, "NOT_IN_FILE"))
    take = read_take(SAMPLES / "85_02.c3d", extended)
    assert not take.observed[:, -1].any()
    assert take.observed[:, :-1].all()


def test_marker_labels_and_sha256(sample_takes):
    labels = marker_labels(SAMPLES / "02_05.c3d")
    assert sorted(labels) == sorted(CMU41.labels)
    take = sample_takes["02_05.c3d"]
    assert len(take.sha256) == 64 and take.frame_rate == 120.0


def test_write_read_round_trip_keeps_everything(tmp_path, sample_takes):
    source = SAMPLES / "85_02.c3d"
    take = sample_takes["85_02.c3d"]
    removed = np.zeros(take.observed.shape, dtype=bool)
    removed[100:220, CMU41.index("LWRA")] = True
    gapped = take.with_missing(removed)
    moved = gapped.positions.copy()
    moved[:10, CMU41.index("C7")] += 1.5  # a recognisable change that must survive the trip
    target = tmp_path / "out.c3d"
    write_filled_c3d(source, gapped.with_positions(moved), target)

    back = read_take(target, CMU41)
    np.testing.assert_allclose(back.positions, moved, atol=1e-3, equal_nan=True)
    assert not back.observed[100:220, CMU41.index("LWRA")].any()
    before, after = ezc3d.c3d(str(source)), ezc3d.c3d(str(target))
    assert after["parameters"]["POINT"]["LABELS"]["value"] == before["parameters"]["POINT"]["LABELS"]["value"]
    assert after["header"]["points"]["frame_rate"] == before["header"]["points"]["frame_rate"]
    assert after["data"]["points"].shape == before["data"]["points"].shape
    np.testing.assert_array_equal(after["data"]["analogs"], before["data"]["analogs"])


def test_refuses_to_write_over_the_input(tmp_path, sample_takes):
    source = tmp_path / "copy.c3d"
    source.write_bytes((SAMPLES / "85_02.c3d").read_bytes())
    with pytest.raises(C3DError, match="refusing to write over the input"):
        write_filled_c3d(source, sample_takes["85_02.c3d"], source)


def test_bad_files_fail_with_the_file_named(tmp_path):
    empty = tmp_path / "empty.c3d"
    empty.write_bytes(b"")
    with pytest.raises(C3DError, match=r"empty\.c3d: file is empty"):
        read_take(empty, CMU41)
    text = tmp_path / "notes.c3d"
    text.write_bytes(b"hello world" * 100)
    with pytest.raises(C3DError, match=r"notes\.c3d: not a C3D file"):
        read_take(text, CMU41)
    truncated = tmp_path / "cut.c3d"
    truncated.write_bytes((SAMPLES / "85_02.c3d").read_bytes()[:5000])
    with pytest.raises(C3DError, match=r"cut\.c3d"):
        read_take(truncated, CMU41)


def test_a_truncated_copy_fails_before_reading(tmp_path):
    data = (SAMPLES / "85_02.c3d").read_bytes()
    half = tmp_path / "half.c3d"
    half.write_bytes(data[: len(data) // 2])
    with pytest.raises(C3DError, match=r"half\.c3d: truncated \(the header declares \d+ bytes of data"):
        read_take(half, CMU41)
