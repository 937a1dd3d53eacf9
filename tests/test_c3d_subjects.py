"""Labels are matched ignoring case, and a file with two subjects is never half-read."""

import ezc3d
import numpy as np
import pytest

from mocap_core import CMU41, C3DError, read_take, write_filled_c3d
from mocap_core.io.c3d import marker_labels, read_takes_by_subject
from mocap_core.markerset import canonical_label
from tests.conftest import CMU41_DIR, SAMPLES

SOURCE = SAMPLES / "85_02.c3d"  # Male:* labels, 41 markers, 810 frames
SHIFT = np.array([1000.0, 0.0, 0.0])


def _relabelled(tmp_path, name, labels):
    c3d = ezc3d.c3d(str(SOURCE))
    c3d["parameters"]["POINT"]["LABELS"]["value"] = labels
    path = tmp_path / name
    c3d.write(str(path))
    return path


@pytest.fixture
def two_subjects(tmp_path):
    """Alice:* and Bob:* (41 markers each); Bob is Alice moved 1 m along x."""
    c3d = ezc3d.c3d(str(SOURCE))
    names = [canonical_label(x) for x in c3d["parameters"]["POINT"]["LABELS"]["value"]]
    points = c3d["data"]["points"]
    bob = points.copy()
    bob[:3] += SHIFT[:, None, None]
    c3d["data"]["points"] = np.concatenate([points, bob], axis=1)
    meta = c3d["data"]["meta_points"]
    for key in ("residuals", "camera_masks"):
        meta[key] = np.concatenate([meta[key], meta[key]], axis=1)
    c3d["parameters"]["POINT"]["LABELS"]["value"] = [f"Alice:{x}" for x in names] + [f"Bob:{x}" for x in names]
    c3d["parameters"]["POINT"]["DESCRIPTIONS"]["value"] = [""] * 82
    path = tmp_path / "two.c3d"
    c3d.write(str(path))
    return path


def test_two_subjects_are_refused_by_read_take(two_subjects):
    with pytest.raises(C3DError, match=r"two\.c3d: holds 2 subjects \(Alice, Bob\); read each with read_takes_by"):
        read_take(two_subjects, CMU41)
    with pytest.raises(C3DError, match=r"two\.c3d: holds 2 subjects"):
        read_take(two_subjects)  # the file's own labels: the same two subjects


def test_each_subject_is_its_own_take(two_subjects):
    takes = read_takes_by_subject(two_subjects, CMU41)
    assert list(takes) == ["Alice", "Bob"]
    single = read_take(SOURCE, CMU41)
    np.testing.assert_array_equal(takes["Alice"].positions, single.positions)
    np.testing.assert_allclose(takes["Bob"].positions, single.positions + SHIFT, atol=1e-3)
    assert takes["Alice"].observed.all() and takes["Bob"].observed.all()  # counts are true for both
    no_set = read_takes_by_subject(two_subjects)
    assert sorted(no_set["Bob"].labels) == sorted(CMU41.labels)


def test_a_subject_is_written_back_to_its_own_points(two_subjects, tmp_path):
    takes = read_takes_by_subject(two_subjects, CMU41)
    moved = takes["Bob"].positions.copy()
    moved[:10, CMU41.index("C7")] += 7.0
    with pytest.raises(C3DError, match=r"two\.c3d: holds 2 subjects .*name the one to write"):
        write_filled_c3d(two_subjects, takes["Bob"].with_positions(moved), tmp_path / "out.c3d")
    write_filled_c3d(two_subjects, takes["Bob"].with_positions(moved), tmp_path / "out.c3d", subject="Bob")
    back = read_takes_by_subject(tmp_path / "out.c3d", CMU41)
    np.testing.assert_allclose(back["Bob"].positions, moved, atol=1e-3)
    np.testing.assert_allclose(back["Alice"].positions, takes["Alice"].positions, atol=1e-3)


def test_one_prefix_and_no_prefix_is_one_subject():
    # HDM05 files: Bastian:* markers and unprefixed unlabelled points (*0, *1, *2).
    hdm = CMU41_DIR / "HDM_dg_06-03_03_120.c3d"
    if not hdm.exists():
        pytest.skip("../shared/data/cmu41 is not present")
    assert read_take(hdm, CMU41).observed.all()
    assert list(read_takes_by_subject(hdm, CMU41)) == ["Daniel"]


def test_lower_case_labels_match_the_marker_set(tmp_path):
    labels = ezc3d.c3d(str(SOURCE))["parameters"]["POINT"]["LABELS"]["value"]
    lower = _relabelled(tmp_path, "lower.c3d", [x.lower() for x in labels])
    take = read_take(lower, CMU41)
    np.testing.assert_array_equal(take.positions, read_take(SOURCE, CMU41).positions)
    assert take.observed.all() and take.ignored_points == ()
    assert "lfhd" in marker_labels(lower)  # the file's own spelling is kept
    moved = take.positions.copy()
    moved[:5, CMU41.index("LFHD")] += 3.0
    write_filled_c3d(lower, take.with_positions(moved), tmp_path / "out.c3d")
    np.testing.assert_allclose(read_take(tmp_path / "out.c3d", CMU41).positions, moved, atol=1e-3)


def test_an_exact_label_wins_over_one_differing_in_case(tmp_path):
    labels = list(ezc3d.c3d(str(SOURCE))["parameters"]["POINT"]["LABELS"]["value"])
    lfhd = [canonical_label(x) for x in labels].index("LFHD")
    c7 = [canonical_label(x) for x in labels].index("C7")
    labels[c7] = "Male:lfhd"  # now both Male:LFHD and Male:lfhd; C7 is missing
    path = _relabelled(tmp_path, "both.c3d", labels)
    take = read_take(path, CMU41)
    plain = read_take(SOURCE, CMU41)
    np.testing.assert_array_equal(take.positions[:, CMU41.index("LFHD")], plain.positions[:, CMU41.index("LFHD")])
    assert not take.observed[:, CMU41.index("C7")].any() and lfhd != c7
