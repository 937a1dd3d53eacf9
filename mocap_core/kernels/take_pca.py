"""The per-marker weighted PCA of a take (the extension of ``fillers.trial_pca`` where the
paper's reconstruction cannot run): for each gapped marker, a PCA (``variance_share`` of the
variance) of all coordinates relative to the per-frame marker centroid over the frames where
that marker is seen, each coordinate weighted by exp(-d²/2σ²) of its mean distance d to that
marker (σ = ``scale_mm``; coordinates weighing less than ``min_weight`` left out); the missing
coordinates of each frame from the seen ones by least squares regularised as the PPCA
posterior mean (prior variance = eigenvalue, noise = mean discarded eigenvalue); started from
linear interpolation (or a given estimate) and iterated ``n_iterations`` times. Frames that
share a missing pattern share its sums and one map per pattern."""

from __future__ import annotations

import numpy as np

from mocap_core.kernels.subspace import pattern_groups

KIND_GRAM_BYTES = 64 * 2**20
MAX_PATTERN_LOOP = 64  # more missing patterns per marker: one latent projection per row instead


def eig_descending(cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues (clipped at 0) and eigenvectors of a symmetric matrix, largest first."""
    lam, vec = np.linalg.eigh(cov)
    return np.maximum(lam[::-1], 0.0), vec[:, ::-1]


def n_for_share(values: np.ndarray, share: float) -> int:
    """Smallest count whose cumulative sum reaches ``share`` of the total."""
    total = values.sum()
    return int(np.searchsorted(np.cumsum(values), share * total - 1e-12 * total) + 1) if total > 0 else 1


def linear_fill(x: np.ndarray, seen: np.ndarray, frames: np.ndarray, wanted: np.ndarray | None = None) -> np.ndarray:
    """Each marker's gaps by linear interpolation in ``frames`` (constant beyond its ends); only
    the markers ``wanted`` (markers,) if given."""
    out = x.copy()
    gapped = ~seen.all(axis=0) & seen.any(axis=0)
    for j in np.flatnonzero(gapped if wanted is None else gapped & wanted):
        s = seen[:, j]
        for c in range(3):
            out[~s, j, c] = np.interp(frames[~s], frames[s], x[s, j, c])
    return out


def fill_by_take_pca(
    seen: np.ndarray,
    frames: np.ndarray,
    todo: np.ndarray,
    dist: np.ndarray,
    out: np.ndarray,
    start: np.ndarray | None = None,
    *,
    scale_mm: float,
    variance_share: float,
    n_iterations: int,
    min_weight: float = 0.0,
) -> None:
    """Fill markers ``todo`` of ``out`` (frames, markers, 3; NaN gaps) in place, ``seen`` the
    (frames, markers) samples observed originally, ``dist`` the (markers, markers) mean distances,
    ``start`` a first guess (NaN where none) instead of linear interpolation."""
    n = len(seen)
    gaps = np.isnan(out[:, :, 0])
    # linear interpolation where no better first guess is given
    wanted = None if start is None else (gaps & np.isnan(start).any(axis=2)).any(axis=0)
    est = linear_fill(out, ~gaps, frames.astype(float), wanted)
    if start is not None:
        est = np.where(gaps[..., None] & ~np.isnan(start), start, est)
    weight = np.exp(-(dist**2) / (2 * scale_mm**2))
    np.fill_diagonal(weight, 1.0)  # a marker seen only between the sampled frames has a NaN distance row
    groups = pattern_groups(~seen)  # which markers each frame sees
    kinds = np.stack([observed for observed, _ in groups])
    kind = np.empty(n, dtype=np.int64)
    for j, (_, rows) in enumerate(groups):
        kind[rows] = j
    # few distinct patterns (one per window under the paper's protocol): per-pattern sums,
    # while their scatter matrices fit in KIND_GRAM_BYTES
    d = 3 * seen.shape[1]
    few = len(kinds) <= min(KIND_GRAM_BYTES // (8 * d * d), n // 16)
    seen3 = np.repeat(kinds, 3, axis=1).astype(float)  # (patterns, columns)
    n_missing = (~seen).sum(axis=0)
    hides = (~kinds[:, todo]).T.astype(float)  # (todo, patterns): which patterns hide each marker
    # per pattern, the markers of ``todo`` it hides (their slots): one product per pattern
    slots = [np.flatnonzero(~kinds[j, todo]) for j in range(len(kinds))]
    slot = np.full((len(kinds), len(todo)), -1)
    for j, hidden in enumerate(slots):
        slot[j, hidden] = np.arange(len(hidden))
    # every pattern's (d, 3 x its hidden markers) map, row-major in one buffer: one write per marker
    width = 3 * np.array([len(hidden) for hidden in slots])
    base = np.concatenate([[0], np.cumsum(d * width)])
    for _ in range(n_iterations):
        centroid = np.einsum("fmc->fc", est) / est.shape[1]
        y = (est - centroid[:, None]).reshape(n, -1)
        if few:
            kind_sum = np.stack([y[rows].sum(axis=0) for _, rows in groups])
            kind_gram = np.stack([y[rows].T @ y[rows] for _, rows in groups]).reshape(len(groups), -1)
            total, gram = kind_sum.sum(axis=0), kind_gram.sum(axis=0).reshape(d, d)
            gap_sums, gap_grams = hides @ kind_sum, hides @ kind_gram  # one product for all markers
        else:
            total, gram = y.sum(axis=0), y.T @ y
        new = est.copy()
        map_buffer, offset_buffer = np.zeros(base[-1]), np.zeros(int(width.sum()))
        by_pattern = np.zeros(len(todo), dtype=bool)  # the markers mapped per pattern
        for at, i in enumerate(todo):
            hiding = np.flatnonzero(~kinds[:, i])  # the patterns that hide marker i
            count = n - n_missing[i]
            if count < 2:
                continue
            if few:  # sums over the patterns that hide marker i
                gap_sum, gap_gram = gap_sums[at], gap_grams[at].reshape(d, d)
            else:
                y_gap = y[~seen[:, i]]
                gap_sum, gap_gram = y_gap.sum(axis=0), y_gap.T @ y_gap
            # the coordinates that weigh in for marker i (all by default)
            cols = np.flatnonzero(np.repeat(weight[i] >= min_weight, 3))  # marker i's own kept
            own = int(np.searchsorted(cols, 3 * i))  # marker i's x within cols
            mean = ((total - gap_sum) / count)[cols]
            w = np.repeat(weight[i], 3)[cols]
            cov = ((gram - gap_gram)[np.ix_(cols, cols)] / count - np.outer(mean, mean)) * np.outer(w, w)
            lam, vec = eig_descending(cov)
            k = min(n_for_share(lam, variance_share), len(lam) - 1)
            noise = max(float(lam[k:].mean()), 1e-6 * float(lam[0]), 1e-12)
            u = vec[:, :k]
            seen_cols = seen3[hiding][:, cols]
            # PPCA posterior mean: (I - U_hᵀU_h)/noise + Λ⁻¹ in the latent space, per pattern
            outer = (u[:, :, None] * u[:, None, :]).reshape(len(cols), k * k)
            a = (np.eye(k) - ((1.0 - seen_cols) @ outer).reshape(len(hiding), k, k)) / noise
            a += np.diag(1.0 / np.maximum(lam[:k], 1e-12))
            gain = np.linalg.solve(a, np.broadcast_to(u[own : own + 3].T, (len(hiding), k, 3)))
            if len(hiding) <= MAX_PATTERN_LOOP:  # per pattern, a map from its seen coordinates
                maps = seen_cols[:, :, None] * ((w[:, None] * u) @ gain) / (noise * w[own])
                offsets = mean[own : own + 3] - mean @ maps  # (patterns, 3)
                # applied below, with the pattern's other markers
                column = 3 * slot[hiding, at][:, None] + np.arange(3)  # (patterns, 3) in each map
                at_row = base[hiding][:, None, None] + cols[None, :, None] * width[hiding][:, None, None]
                map_buffer[at_row + column[:, None, :]] = maps
                offset_buffer[(base[hiding] // d)[:, None] + column] = offsets
                by_pattern[at] = True
            else:  # many patterns: through the latent space, row by row
                gap_rows = np.flatnonzero(~seen[:, i])
                position = np.full(len(kinds), -1)
                position[hiding] = np.arange(len(hiding))
                proj = ((y[np.ix_(gap_rows, cols)] - mean) * seen3[kind[gap_rows]][:, cols]) @ (w[:, None] * u)
                z = np.einsum("rk,rkj->rj", proj, gain[position[kind[gap_rows]]]) / noise
                new[gap_rows, i] = mean[own : own + 3] + z / w[own] + centroid[gap_rows]
        for j, (_, rows) in enumerate(groups):
            mapped = by_pattern[slots[j]]
            if mapped.any():
                pattern_map = map_buffer[base[j] : base[j + 1]].reshape(d, width[j])
                pattern_offset = offset_buffer[base[j] // d : base[j + 1] // d]
                z = (y[rows] @ pattern_map + pattern_offset).reshape(len(rows), -1, 3)
                new[np.ix_(rows, todo[slots[j][mapped]])] = z[:, mapped] + centroid[rows, None]
        est = new
    out[:, todo] = est[:, todo]
