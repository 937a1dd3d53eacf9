"""Where other subjects wear a marker, for the markers a take never shows.

Training: for each marker, its ``N_PARTNERS`` partners whose distance to it varies least within
the training takes; for every ordered triple of them (origin, z towards the second, y normal
to the plane of the third) the marker's mean position in the triple's frame, and how
consistent that position is: its variance between the training takes' means plus the mean
variance within a take. Filling: a marker the take never shows is placed, frame by frame, in
the frame of the most consistent triple whose members the take shows almost throughout, at
the training takes' mean position there weighted by how closely each take wears the markers
this take shows (``similarity_weights``: labs and subjects differ in where they put a thigh
or a shin marker, and one that wears the others alike tends to wear this one alike too).
benchmarks/learnt_placement.py measures it against adaptive on never-seen markers.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mocap_core.kernels.rigid import distance_spread
from mocap_core.tuned import SIMILARITY_TEMPERATURE

N_PARTNERS = 7
MAX_FRAMES = 40  # per training take: enough for a mean position and its spread, and training stays fast
USABLE_SHARE = 0.9  # a partner must be seen in this share of the take's frames
PER_TAKE_TRIPLES = 32  # most consistent triples of each marker whose per-take positions are kept
TRAINING_SPREAD_WEIGHT = 1.0  # with_subject: the training's spread of a triple, added to the subject's to rank it


@dataclass(frozen=True)
class Placements:
    refs: np.ndarray  # (markers, triples, 3) partner triples, most consistent first; -1 = none
    local: np.ndarray  # (markers, triples, 3) the marker's mean position in each triple's frame
    spread: np.ndarray  # (markers, triples) its variance between the training takes plus within one (mm^2)
    take_local: np.ndarray | None = None  # (takes, markers, PER_TAKE_TRIPLES, 3) each take's mean; NaN: none


def frame_axes(positions: np.ndarray, refs) -> tuple[np.ndarray, np.ndarray]:
    """Origin (..., 3) and axes (..., 3, 3), one axis per row, of the frame of the three ``refs``
    (marker indices into axis -2 of ``positions``)."""
    origin = positions[..., refs[0], :]
    z = positions[..., refs[1], :] - origin
    z = z / np.linalg.norm(z, axis=-1, keepdims=True)
    y = np.cross(z, positions[..., refs[2], :] - origin)
    y = y / np.linalg.norm(y, axis=-1, keepdims=True)
    return origin, np.stack([np.cross(y, z), y, z], axis=-2)


def _thinned(positions: np.ndarray) -> np.ndarray:
    return positions[:: max(1, -(-len(positions) // MAX_FRAMES))]


def _finite_mean(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean over axis 0 of the rows finite in every coordinate (last axis; NaN where none), and
    their count."""
    finite = np.isfinite(x).all(axis=-1, keepdims=True)
    count = finite.sum(axis=0)
    with np.errstate(invalid="ignore"):
        mean = np.where(count > 0, np.where(finite, x, 0.0).sum(axis=0) / np.maximum(count, 1), np.nan)
    return mean, count[..., 0]


def _between_takes(means: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Of per-take mean positions (takes, ..., 3): their mean, how many takes have one, and
    their variance between the takes (summed over the axes, unbiased)."""
    centre, count = _finite_mean(means)
    between = _finite_mean((means - centre) ** 2)[0].sum(axis=-1) * count / np.maximum(count - 1, 1)
    return centre, count, between


def fit_placements(takes: Sequence) -> Placements:
    """Learn every marker's partner triples and mean local positions from ``takes`` (objects
    with ``positions``, (frames, markers, 3), NaN where missing)."""
    samples = [_thinned(t.positions) for t in takes]
    n_markers = samples[0].shape[1]
    frames = np.concatenate(samples)  # every take's thinned frames, and which take each is from
    one_hot = np.repeat(np.arange(len(samples)), [len(p) for p in samples])[None] == np.arange(len(samples))[:, None]
    one_hot = one_hot.astype(float)
    spreads = np.stack([distance_spread(p, max_frames=len(p)) for p in samples])  # (takes, m, m), NaN: unseen
    seen = np.isfinite(spreads)
    variability = np.where(
        seen.any(axis=0), np.where(seen, spreads, 0.0).sum(axis=0) / np.maximum(seen.sum(axis=0), 1), np.inf
    )
    n_triples = N_PARTNERS * (N_PARTNERS - 1) * (N_PARTNERS - 2)
    refs = np.full((n_markers, n_triples, 3), -1, dtype=np.int64)
    local = np.zeros((n_markers, n_triples, 3))
    spread = np.full((n_markers, n_triples), np.inf)
    take_local = np.full((len(samples), n_markers, PER_TAKE_TRIPLES, 3), np.nan)
    for marker in range(n_markers):
        ranked = np.argsort(variability[marker])
        partners = [int(j) for j in ranked if j != marker and np.isfinite(variability[marker, j])]
        triples = np.array(list(itertools.permutations(partners[:N_PARTNERS], 3)), dtype=np.int64).reshape(-1, 3)
        if not len(triples):
            continue
        origin, axes = frame_axes(frames, triples.T)  # (frames, triples, ...)
        position = np.einsum("ftij,ftj->fti", axes, frames[:, None, marker] - origin)
        finite = np.isfinite(position).all(axis=2)  # (frames, triples)
        counts = one_hot @ finite  # (takes, triples)
        sums = (one_hot @ np.where(finite[..., None], position, 0.0).reshape(len(frames), -1)).reshape(*counts.shape, 3)
        squares = one_hot @ np.where(finite, (position**2).sum(axis=2), 0.0)
        with np.errstate(invalid="ignore", divide="ignore"):
            means = np.where(counts[..., None] >= 2, sums / counts[..., None], np.nan)  # (takes, triples, 3)
            within = (squares / counts - (means**2).sum(axis=2))[..., None]  # (takes, triples, 1)
        centre, n_takes, between = _between_takes(means)
        score = np.where(n_takes >= 1, between + _finite_mean(within)[0][..., 0], np.inf)  # one take: no spread
        order = [t for t in np.argsort(score, kind="stable") if np.isfinite(score[t])]
        refs[marker, : len(order)] = triples[order]
        local[marker, : len(order)] = centre[order]
        spread[marker, : len(order)] = score[order]
        kept = order[:PER_TAKE_TRIPLES]
        take_local[:, marker, : len(kept)] = means[:, kept]
    return Placements(refs=refs, local=local, spread=spread, take_local=take_local)


def _own_local(positions: np.ndarray, placements: Placements, usable: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per marker the take shows almost throughout, its mean position (markers, 3; NaN for the
    others) in its most consistent triple with per-take positions that the take shows too, and
    that triple's index (-1: none)."""
    refs = placements.refs[:, : placements.take_local.shape[2]]
    fits = (refs >= 0).all(axis=2) & usable[np.maximum(refs, 0)].all(axis=2) & usable[:, None]
    best = np.where(fits.any(axis=1), np.argmax(fits, axis=1), -1)
    frames = _thinned(positions)
    own = np.full((positions.shape[1], 3), np.nan)
    for marker in np.flatnonzero(best >= 0):
        origin, axes = frame_axes(frames, refs[marker, best[marker]])
        own[marker] = _finite_mean(np.einsum("fij,fj->fi", axes, frames[:, marker] - origin))[0]
    return own, best


def similarity_weights(positions: np.ndarray, placements: Placements, usable: np.ndarray) -> np.ndarray | None:
    """(takes,) weight of each training take, exp(-d / 2T) with d the mean over the markers the
    take shows of their squared distance from that take's position, in units of its variance
    between the training takes, and T = ``SIMILARITY_TEMPERATURE``; None without per-take positions."""
    if placements.take_local is None:
        return None
    own, best = _own_local(positions, placements, usable)
    shown = np.flatnonzero(best >= 0)
    theirs = placements.take_local[:, shown, best[shown]]  # (takes, shown, 3)
    between = _between_takes(theirs)[2]
    with np.errstate(invalid="ignore"):
        distance = ((theirs - own[shown]) ** 2).sum(axis=-1) / np.maximum(between, 1.0)  # mm^2 floor
    d = _finite_mean(distance.T[..., None])[0][..., 0]  # (takes,), NaN: shares no marker with the take
    if not np.isfinite(d).any():
        return None
    return np.where(np.isfinite(d), np.exp(-(d - np.nanmin(d)) / (2 * SIMILARITY_TEMPERATURE)), 0.0)


def place_unseen(positions: np.ndarray, placements: Placements) -> tuple[np.ndarray, np.ndarray]:
    """(frames, markers, 3) estimates of the markers ``positions`` never shows (NaN elsewhere,
    and in frames where a partner is missing), and (frames, markers) the per-axis variance the
    training takes expect of each (its guide in the ensemble; NaN where none)."""
    observed = ~np.isnan(positions[..., 0])
    usable = observed.mean(axis=0) >= USABLE_SHARE
    out = np.full(positions.shape, np.nan)
    guide = np.full(observed.shape, np.nan)
    unseen = np.flatnonzero(~observed.any(axis=0))
    weights = similarity_weights(positions, placements, usable) if len(unseen) else None
    for marker in unseen:
        valid = (placements.refs[marker] >= 0).all(axis=1)
        fits = valid & usable[np.maximum(placements.refs[marker], 0)].all(axis=1)
        if not fits.any():
            continue
        best = int(np.argmax(fits))  # the most consistent triple the take shows
        local = placements.local[marker, best]
        if weights is not None and best < placements.take_local.shape[2]:
            theirs = placements.take_local[:, marker, best]
            w = np.where(np.isfinite(theirs).all(axis=1), weights, 0.0)
            if w.sum() > 0:
                local = (w[:, None] * np.nan_to_num(theirs)).sum(axis=0) / w.sum()
        origin, axes = frame_axes(positions, placements.refs[marker, best])
        out[:, marker] = origin + local @ axes
        guide[:, marker] = np.where(np.isfinite(out[:, marker, 0]), placements.spread[marker, best] / 3.0, np.nan)
    return out, guide


def with_subject(placements: Placements, subject: Placements) -> Placements:
    """``placements`` with every marker that ``subject`` (fitted on takes of one subject) places
    taken from there instead: that subject's own mean position, no longer weighted by the
    training takes'; markers it never shows keep the training takes' placement.

    The subject's triples are ranked by their spread in the subject's takes plus
    ``TRAINING_SPREAD_WEIGHT`` times their spread in the training: one or two takes cannot show
    that a triple moves against the marker between takes (the wrist bar turns with the forearm
    against the elbow, and in a gait trial it hardly turns at all), the training's takes can.
    Triples the training has no spread for are not used; a marker left with none keeps the
    training's placement."""
    if subject.refs.shape != placements.refs.shape:
        shapes = f"{subject.refs.shape[:2]} against the model's {placements.refs.shape[:2]}"
        raise ValueError(f"subject placements of another shape (markers, triples): {shapes}")
    refs, local, spread = placements.refs.copy(), placements.local.copy(), placements.spread.copy()
    placed = np.zeros(len(refs), dtype=bool)
    for marker in np.flatnonzero((subject.refs >= 0).all(axis=2).any(axis=1)):
        training = {
            tuple(r): s for r, s in zip(placements.refs[marker].tolist(), placements.spread[marker], strict=True)
        }
        theirs = np.array([training.get(tuple(r), np.inf) for r in subject.refs[marker].tolist()])
        usable = (subject.refs[marker] >= 0).all(axis=1) & np.isfinite(subject.spread[marker])
        score = np.where(usable, subject.spread[marker] + TRAINING_SPREAD_WEIGHT * theirs, np.inf)
        order = [t for t in np.argsort(score, kind="stable") if np.isfinite(score[t])]
        if not order:
            continue
        placed[marker] = True
        refs[marker], spread[marker] = -1, np.inf
        refs[marker, : len(order)] = subject.refs[marker, order]
        local[marker, : len(order)] = subject.local[marker, order]
        spread[marker, : len(order)] = subject.spread[marker, order]
    take_local = placements.take_local
    if take_local is not None:  # no per-take positions for the subject's markers: their own mean is used
        take_local = np.where(placed[None, :, None, None], np.nan, take_local)
    return Placements(refs=refs, local=local, spread=spread, take_local=take_local)
