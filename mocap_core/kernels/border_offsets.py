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


@dataclass(frozen=True)
class Borders:
    """Every missing sample (``frames``, ``markers``), its gap's first frame ``start`` and stop
    ``stop`` (exclusive), and the observed trajectory extrapolated into the gap's first and last
    frames (``(s, 3)``, NaN where that border has no two observed frames)."""

    frames: np.ndarray
    markers: np.ndarray
    start: np.ndarray
    stop: np.ndarray
    entry: np.ndarray
    exit: np.ndarray


def gap_borders(positions: np.ndarray, observed: np.ndarray) -> Borders:
    """The borders of every gap of ``positions`` (frames, markers, 3), ``observed`` (frames, markers)."""
    n = len(observed)
    index = np.arange(n)[:, None]
    last_seen = np.maximum.accumulate(np.where(observed, index, -1), axis=0)
    next_seen = np.minimum.accumulate(np.where(observed, index, n)[::-1], axis=0)[::-1]
    t, i = np.nonzero(~observed)
    start, stop = last_seen[t, i] + 1, next_seen[t, i]

    def extrapolated(edge: np.ndarray, away: int) -> np.ndarray:
        """From the observed frame ``edge`` and the one beyond it (``edge + away``)."""
        beyond = edge + away
        usable = (edge >= 0) & (edge < n) & (beyond >= 0) & (beyond < n)
        edge, beyond = np.clip(edge, 0, n - 1), np.clip(beyond, 0, n - 1)
        usable &= observed[beyond, i]
        return np.where(usable[:, None], 2 * positions[edge, i] - positions[beyond, i], np.nan)

    return Borders(t, i, start, stop, extrapolated(start - 1, -1), extrapolated(stop, 1))


SAMPLES_AT_ONCE = 65536  # bounds the work arrays: (estimators, samples, 3) per chunk


def remove_border_offsets(estimates: np.ndarray, borders: Borders, tau_frames: float) -> None:
    """Take each gap's border offsets (see the module) off ``estimates`` (..., frames, markers, 3),
    every leading index one estimator's, in place. The offsets are read per gap first, so that
    correcting one gap's samples never moves the border another chunk reads."""
    t, i, n = borders.frames, borders.markers, estimates.shape[-3]
    first, last = np.clip(borders.start, 0, n - 1), np.clip(borders.stop - 1, 0, n - 1)
    _, one, gap = np.unique(borders.start * estimates.shape[-2] + i, return_index=True, return_inverse=True)
    entry_offset = np.nan_to_num(estimates[..., first[one], i[one], :] - borders.entry[one])  # (..., gaps, 3)
    exit_offset = np.nan_to_num(estimates[..., last[one], i[one], :] - borders.exit[one])
    for at in range(0, len(t), SAMPLES_AT_ONCE):
        part = slice(at, at + SAMPLES_AT_ONCE)
        from_entry = np.exp(-(t[part] - borders.start[part]) / tau_frames)[:, None]
        from_exit = np.exp(-(borders.stop[part] - 1 - t[part]) / tau_frames)[:, None]
        g = gap.ravel()[part]
        estimates[..., t[part], i[part], :] -= entry_offset[..., g, :] * from_entry + exit_offset[..., g, :] * from_exit
