"""Border offsets: an estimate that starts a gap away from where the marker just was is off by
about as much in the gap's first frames.

At each border of a gap, the observed trajectory extrapolated by one frame (constant velocity
from the two observed frames next to the gap) says where the marker is in the gap's first
(or last) frame. The estimate's offset from there is taken off, decaying into the gap as
exp(-frames from that border / tau). A border without two observed frames next to it (the
take's ends, a marker seen for a single frame) corrects nothing; nor does a gap with no
estimate at its border frame."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mocap_core.kernels.continuity import border_distances
from mocap_core.kernels.gaps import gap_ids


@dataclass(frozen=True)
class Borders:
    """Every missing sample (``frames``, ``markers``), its gap (``gap``, an index into the per-gap
    arrays) and its frames ``since_start`` and ``until_stop`` from the gap's first and last frame;
    per gap, its ``marker``, ``first`` and ``last`` frame, and the observed trajectory extrapolated
    into them (``entry``, ``exit`` (gaps, 3), NaN where that border has no two observed frames)."""

    frames: np.ndarray
    markers: np.ndarray
    gap: np.ndarray
    since_start: np.ndarray
    until_stop: np.ndarray
    marker: np.ndarray
    first: np.ndarray
    last: np.ndarray
    entry: np.ndarray
    exit: np.ndarray


def gap_borders(positions: np.ndarray, observed: np.ndarray) -> Borders:
    """The borders of every gap of ``positions`` (frames, markers, 3), ``observed`` (frames, markers)."""
    n = len(observed)
    since, until = border_distances(observed)  # inf where the take's end comes first
    t, i = np.nonzero(~observed)
    since_start = np.minimum(since[t, i], t + 1).astype(np.int64) - 1
    until_stop = np.minimum(until[t, i], n - t).astype(np.int64) - 1
    gap = gap_ids(~observed)[t, i]
    one = np.empty(int(gap.max()) + 1 if len(gap) else 0, dtype=np.int64)
    one[gap] = np.arange(len(gap))  # any sample of each gap
    marker, first, last = i[one], (t - since_start)[one], (t + until_stop)[one]

    def extrapolated(edge: np.ndarray, away: int) -> np.ndarray:
        """From the observed frame ``edge`` and the one beyond it (``edge + away``)."""
        beyond = edge + away
        usable = (edge >= 0) & (edge < n) & (beyond >= 0) & (beyond < n)
        edge, beyond = np.clip(edge, 0, n - 1), np.clip(beyond, 0, n - 1)
        usable &= observed[beyond, marker]
        return np.where(usable[:, None], 2 * positions[edge, marker] - positions[beyond, marker], np.nan)

    entry, exit_ = extrapolated(first - 1, -1), extrapolated(last + 1, 1)
    return Borders(t, i, gap, since_start, until_stop, marker, first, last, entry, exit_)


SAMPLES_AT_ONCE = 65536  # bounds the work arrays: (estimators, samples, 3) per chunk


def remove_border_offsets(estimates: np.ndarray, borders: Borders, tau_frames: float) -> None:
    """Take each gap's border offsets (see the module) off ``estimates`` (..., frames, markers, 3),
    every leading index one estimator's, in place. The offsets are read per gap first, so that
    correcting one gap's samples never moves the border another chunk reads."""
    b = borders
    entry_offset = np.nan_to_num(estimates[..., b.first, b.marker, :] - b.entry)  # (..., gaps, 3)
    exit_offset = np.nan_to_num(estimates[..., b.last, b.marker, :] - b.exit)
    for at in range(0, len(b.frames), SAMPLES_AT_ONCE):
        part = slice(at, at + SAMPLES_AT_ONCE)
        from_entry = np.exp(-b.since_start[part] / tau_frames)[:, None]
        from_exit = np.exp(-b.until_stop[part] / tau_frames)[:, None]
        g = b.gap[part]
        change = entry_offset[..., g, :] * from_entry + exit_offset[..., g, :] * from_exit
        estimates[..., b.frames[part], b.markers[part], :] -= change


def remove_border_offsets_at(estimates: np.ndarray, at: np.ndarray, borders: Borders, tau_frames: float) -> None:
    """``remove_border_offsets`` of ``estimates`` (..., s, 3) held at the samples ``at`` only (increasing
    indices into ``borders.frames``), which must hold the first and last sample of each of their gaps:
    the same numbers, without the (frames, markers, 3) arrays."""
    b = borders
    width = int(b.markers.max()) + 1 if len(b.markers) else 1
    held = b.frames[at] * width + b.markers[at]  # increasing, as ``np.nonzero`` orders the samples

    def held_index(frames: np.ndarray) -> np.ndarray:  # of each gap's sample in ``frames``; unused gaps: any
        return np.minimum(np.searchsorted(held, frames * width + b.marker), max(len(held) - 1, 0))

    if not len(held):
        return
    entry_offset = np.nan_to_num(estimates[..., held_index(b.first), :] - b.entry)  # (..., gaps, 3)
    exit_offset = np.nan_to_num(estimates[..., held_index(b.last), :] - b.exit)
    for start in range(0, len(at), SAMPLES_AT_ONCE):
        part = slice(start, start + SAMPLES_AT_ONCE)
        samples = at[part]
        from_entry = np.exp(-b.since_start[samples] / tau_frames)[:, None]
        from_exit = np.exp(-b.until_stop[samples] / tau_frames)[:, None]
        g = b.gap[samples]
        change = entry_offset[..., g, :] * from_entry + exit_offset[..., g, :] * from_exit
        estimates[..., part, :] -= change
