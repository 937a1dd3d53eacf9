"""Border offsets (``adaptive.border_offsets``): an estimate that starts a gap away from where the
marker just was loses that offset near the border, on real takes."""

import numpy as np
import pytest

from mocap_core import CMU41
from mocap_core.adaptive import AdaptiveFiller
from mocap_core.adaptive.border_offsets import gap_borders, remove_border_offsets
from mocap_core.evaluation.protocol import window_gaps


def _corrected(estimate, gapped, tau_frames=30):
    out = estimate.copy()
    remove_border_offsets(out, gap_borders(gapped.positions, gapped.observed), tau_frames)
    return out


def _offset_estimate(take, mask, offset_mm):
    estimate = np.where(mask[..., None], take.positions + offset_mm, np.nan)
    return estimate, take.with_missing(mask)


def test_a_constant_offset_is_taken_off_near_both_borders_and_less_in_the_middle(sample_takes):
    take = sample_takes["85_02.c3d"]
    marker, start, stop = CMU41.index("RWRA"), 300, 420  # 1 s at 120 Hz
    mask = np.zeros(take.observed.shape, dtype=bool)
    mask[start:stop, marker] = True
    assert take.observed[start - 2 : stop + 2, marker].all()
    estimate, gapped = _offset_estimate(take, mask, np.array([20.0, -10.0, 5.0]))
    corrected = _corrected(estimate, gapped)
    error = np.linalg.norm(corrected[start:stop, marker] - take.positions[start:stop, marker], axis=1)
    before = np.linalg.norm([20.0, -10.0, 5.0])
    assert error[0] < 3.0 and error[-1] < 3.0  # what is left: one frame's constant-velocity extrapolation
    assert 0.6 * before < error[len(error) // 2] < before  # e^-2 of the offset taken off from each side
    np.testing.assert_array_equal(np.isnan(corrected), np.isnan(estimate))  # observed samples untouched


def test_a_border_without_two_observed_frames_corrects_nothing(sample_takes):
    take = sample_takes["85_02.c3d"]
    marker = CMU41.index("LFRM")
    mask = np.zeros(take.observed.shape, dtype=bool)
    mask[1:, marker] = True  # seen in frame 0 only: no velocity there, no border at the end
    estimate, gapped = _offset_estimate(take, mask, 15.0)
    corrected = _corrected(estimate, gapped)
    np.testing.assert_array_equal(corrected, estimate)
    mask[:] = False
    mask[:200, marker] = True  # a gap at the start: only its end corrects
    estimate, gapped = _offset_estimate(take, mask, 15.0)
    corrected = _corrected(estimate, gapped)
    error = np.linalg.norm(corrected[:200, marker] - take.positions[:200, marker], axis=1)
    assert error[-1] < 3.0 and abs(error[0] - np.sqrt(3) * 15.0) < 0.1  # 199 frames from the end: e^-6.6 of it


@pytest.mark.slow
def test_adaptive_with_border_offsets_beats_itself_without_on_a_held_out_subject(liu_model, held_out):
    """Under the protocol at N=15 and 20 (where the Gaussian's own border continuity is off), against
    ``border_offset_s=0`` in the same test; measured 0.94 and 0.95 on this take."""
    sums = {0.25: 0.0, 0.0: 0.0}
    for n_missing in (15, 20):
        mask = window_gaps(held_out.n_frames, held_out.n_markers, n_missing, 120, 0) & held_out.observed
        gapped = held_out.with_missing(mask)
        for border_offset_s in sums:
            filled = AdaptiveFiller(prior_model=liu_model, border_offset_s=border_offset_s).fit().fill(gapped)
            sums[border_offset_s] += float(((filled.take.positions - held_out.positions) ** 2).sum(-1)[mask].sum())
    assert sums[0.25] < 0.98**2 * sums[0.0]


def test_the_correction_in_chunks_equals_the_correction_at_once(sample_takes, monkeypatch):
    """Samples are corrected in chunks; each gap's offsets are read before any is corrected, so a
    chunk never sees a border an earlier chunk already moved."""
    from mocap_core.adaptive import border_offsets

    take = sample_takes["85_02.c3d"]
    mask = window_gaps(take.n_frames, take.n_markers, 10, 120, 0) & take.observed
    rng = np.random.default_rng(0)
    estimate = np.where(mask[..., None], take.positions + rng.normal(0, 5, take.positions.shape), np.nan)
    estimates = np.stack([estimate, estimate + 3.0])  # two members, as the filler passes them
    gapped = take.with_missing(mask)
    whole = _corrected(estimates, gapped)
    monkeypatch.setattr(border_offsets, "SAMPLES_AT_ONCE", 97)
    np.testing.assert_array_equal(_corrected(estimates, gapped), whole)
    assert np.abs(whole - estimates)[..., 0][np.isfinite(whole[..., 0])].max() > 1.0  # it did correct


def test_offsets_removed_at_the_held_samples_only_equal_the_dense_ones_there(sample_takes):
    """A validation pass keeps its members' estimates at the wanted samples and their gaps' border
    samples only (``passes.held_samples``): the border offsets taken off there are the dense ones."""
    from mocap_core.adaptive.border_offsets import remove_border_offsets_at
    from mocap_core.adaptive.passes import held_samples

    take = sample_takes["85_02.c3d"]
    gapped = take.with_missing(window_gaps(take.n_frames, take.n_markers, 10, 120, 0) & take.observed)
    rng = np.random.default_rng(0)
    estimate = np.where(gapped.observed[..., None], np.nan, take.positions + rng.normal(0, 20, (1, take.n_markers, 3)))
    wanted = ~gapped.observed & (np.arange(take.n_frames) % 240 < 90)[:, None]  # parts of some gaps
    t, i = held_samples(gapped.observed, wanted)
    assert wanted[t, i].sum() == wanted.sum() and len(t) < (~gapped.observed).sum()
    borders = gap_borders(gapped.positions, gapped.observed)
    width = take.n_markers
    at = np.searchsorted(borders.frames * width + borders.markers, t * width + i)
    held = estimate[t, i][None].copy()
    remove_border_offsets_at(held, at, borders, 30.0)
    dense = _corrected(estimate, gapped)
    np.testing.assert_array_equal(held[0], dense[t, i])
    assert np.abs(held[0] - estimate[t, i]).max() > 1.0  # the offsets were taken off
