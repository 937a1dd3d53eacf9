"""Rigid-body bridging of gaps from the take's own near-rigid marker neighbourhoods.

What Vicon's and Qualisys' rigid-body fill do, with the neighbourhood learnt from the take:

1. Rigidity: for every marker pair, the standard deviation ``s_ij`` over the take of their
   distance (frames where both are seen). Markers on one segment (head band, pelvis, shoe,
   wrist bar) keep ``s_ij`` at a few mm; across a joint it is tens of mm.
2. Donors: each marker's ``n_donors`` most rigid partners, weighted ``1 / (s_ij^2 + noise^2)``
   (inverse variance of the donor's distance; ``noise`` is the marker noise floor).
3. For a missing sample of marker i at frame t and each observed border frame r of its gap
   (the last observed frame before, the first after), the weighted least-squares rigid motion
   (Kabsch) carrying the donors seen at both r and t from their positions at r to those at t
   is applied to marker i's position at r:  x_i(t) = R (x_i(r) - c_r) + c_t.
4. The two border estimates are blended linearly in time (one-sided at the take's ends).

Fewer than three donors seen at both frames: no estimate (NaN). Everything is batched over
all missing samples at once (one 3x3 SVD per sample and border), no loop over frames or gaps.
"""

from __future__ import annotations

import warnings

import numpy as np


def distance_spread(positions: np.ndarray, max_frames: int = 200) -> np.ndarray:
    """(m, m) standard deviation of each marker pair's distance over the frames where both are
    seen (every k-th frame, at most about ``max_frames``); NaN for pairs never seen together."""
    p = positions[:: max(1, len(positions) // max_frames)]
    diff = p[:, :, None] - p[:, None, :]
    d = np.sqrt((diff * diff).sum(axis=-1))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        seen = np.isfinite(d).sum(axis=0)
        out = np.nanstd(d, axis=0)
    out[seen < 3] = np.nan
    np.fill_diagonal(out, np.nan)
    return out


def nearest_observed(observed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(frames, markers) index of the last observed frame at or before each frame and of the
    first at or after it (-1 where there is none)."""
    n = observed.shape[0]
    frames = np.arange(n)[:, None]
    last = np.maximum.accumulate(np.where(observed, frames, -1), axis=0)
    following = np.where(observed, frames, n)
    following = np.minimum.accumulate(following[::-1], axis=0)[::-1]
    return last, np.where(following == n, -1, following)


def _inverse_transpose(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverse transpose of 3x3 matrices stored as (3, 3, s) (rows, columns, batch: every
    operation is on contiguous length-s vectors), by cofactors; and the determinants."""
    cof = np.empty_like(x)
    for r in range(3):
        p, q = x[(r + 1) % 3], x[(r + 2) % 3]
        cof[r, 0] = p[1] * q[2] - p[2] * q[1]
        cof[r, 1] = p[2] * q[0] - p[0] * q[2]
        cof[r, 2] = p[0] * q[1] - p[1] * q[0]
    det = (x[0] * cof[0]).sum(axis=0)
    return cof / np.where(det == 0, 1.0, det), det


def nearest_rotation(m: np.ndarray, n_iterations: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """Batched orthogonal polar factor of (s, 3, 3) matrices by scaled Newton iteration
    (Higham 1986: X <- (g X + X^-T / g) / 2, quadratic convergence: 6 steps reach 1e-14 for
    rotations of the size met between a gap border and the gap), which is the Kabsch rotation
    for m = H^T. Returns the rotations and which are proper (det > 0, not degenerate); the
    rest is left to an SVD."""
    x = np.ascontiguousarray(m.transpose(1, 2, 0))
    x = x / np.maximum(np.sqrt((x * x).sum(axis=(0, 1))), 1e-300)
    inv_t, det0 = _inverse_transpose(x)
    bad = ~(det0 > 1e-9)  # reflections and degenerate sets go to the SVD; iterate on identity
    x[:, :, bad], inv_t[:, :, bad] = np.eye(3)[:, :, None], np.eye(3)[:, :, None]
    for _ in range(n_iterations):
        g = np.sqrt(np.sqrt((inv_t * inv_t).sum(axis=(0, 1)) / np.maximum((x * x).sum(axis=(0, 1)), 1e-300)))
        x = 0.5 * (g * x + inv_t / g)
        inv_t, _ = _inverse_transpose(x)
    converged = np.abs(x - inv_t).max(axis=(0, 1)) < 1e-8  # at the fixed point X = X^-T
    return x.transpose(2, 0, 1), ~bad & converged


def weighted_kabsch_apply(src, dst, weight, point) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Batched: the rigid motion taking ``src`` (s, k, 3) to ``dst`` (s, k, 3) with weights
    (s, k), applied to ``point`` (s, 3). Returns the moved points, which had >= 3 donors, the
    weighted mean squared residual of the donors (how far from rigid they moved), and the
    lever-arm dilution ``1 + |point - centroid|^2 / (weighted donor spread)^2``: a rotation
    error from a residual grows with the point's distance over the donors' spread (one
    heavy donor and a few light ones fit themselves well but pin the rotation poorly)."""
    total = weight.sum(axis=1)
    ok = ((weight > 0).sum(axis=1) >= 3) & (total > 0)
    w = weight / np.where(total > 0, total, 1.0)[:, None]
    c_src = np.einsum("sk,skc->sc", w, src)
    c_dst = np.einsum("sk,skc->sc", w, dst)
    a = src - c_src[:, None]
    b = dst - c_dst[:, None]
    h = np.matmul((a * w[..., None]).transpose(0, 2, 1), b)  # sum_k w a b^T
    rot, proper = nearest_rotation(h.transpose(0, 2, 1))
    hard = np.flatnonzero(~proper & ok)
    if len(hard):  # reflections and near-degenerate donor sets: SVD with the sign fix
        u, _, vt = np.linalg.svd(h[hard])
        sign = np.sign(np.linalg.det(np.matmul(u, vt)))
        vt[:, 2] *= sign[:, None]
        rot[hard] = np.matmul(vt.transpose(0, 2, 1), u.transpose(0, 2, 1))  # R = V U^T
    moved = np.einsum("sij,sj->si", rot, point - c_src) + c_dst
    residual = np.einsum("sk,skc->s", w, (np.matmul(a, rot.transpose(0, 2, 1)) - b) ** 2)
    spread = np.einsum("sk,skc->s", w, a * a)
    lever = ((point - c_src) ** 2).sum(axis=1)
    dilution = 1.0 + lever / np.maximum(spread, 1e-9)
    return moved, ok & np.isfinite(moved).all(axis=1), residual, dilution


def rigid_bridge(
    positions: np.ndarray,
    n_donors: int = 6,
    noise_mm: float = 1.0,
    spread: np.ndarray | None = None,
    step: int = 1,
    wanted: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(frames, markers, 3) rigid-body estimate of every missing sample (NaN elsewhere and
    where no estimate can be made), and (frames, markers) the donors' mean squared residual
    from rigid motion plus ``noise_mm``^2, times the lever-arm dilution (a per-sample guide to
    the estimate's error variance). ``positions`` has NaN where missing; ``spread`` is
    ``distance_spread`` of the take (computed here if not given). With ``step`` > 1 the fit is
    made at every ``step``-th frame of each gap and at its last frame, and interpolated
    linearly in between (the motion of a segment is smooth over a few frames). ``wanted``
    (frames, markers): estimate only the gaps holding one of these samples (the others NaN)."""
    m = positions.shape[1]
    observed = ~np.isnan(positions[:, :, 0])
    out = np.full_like(positions, np.nan)
    quality = np.full(observed.shape, np.nan)
    missing = ~observed & observed.any(axis=0)
    if not missing.any() or m < 4:
        return out, quality
    spread = distance_spread(positions) if spread is None else spread
    rank = np.where(np.isnan(spread), np.inf, spread)
    k = min(n_donors, m - 1)
    donors = np.argsort(rank, axis=1, kind="stable")[:, :k]  # (m, k)
    donor_w = 1.0 / (np.take_along_axis(rank, donors, axis=1) ** 2 + noise_mm**2)  # 0 where never together
    last, following = nearest_observed(observed)
    if wanted is not None:  # a gap is one marker's missing run after its last observed frame
        gap_key = np.arange(m)[None, :] * (len(positions) + 1) + last + 1
        missing &= np.isin(gap_key, gap_key[missing & wanted])
    t, i = np.nonzero(missing)
    start = last[t, i] + 1
    end = np.where(following[t, i] < 0, len(positions), following[t, i]) - 1
    offset = t - start
    fitted = (offset % max(step, 1) == 0) | (t == end)
    tf, jf = t[fitted], i[fitted]
    out[tf, jf], quality[tf, jf] = _bridge_samples(
        positions, observed, tf, jf, last, following, donors, donor_w, noise_mm**2
    )
    if step > 1:
        rest = ~fitted
        tr, jr = t[rest], i[rest]
        lo = start[rest] + (offset[rest] // step) * step
        hi = np.minimum(lo + step, end[rest])
        alpha = ((tr - lo) / (hi - lo))[:, None]
        e_lo, e_hi = out[lo, jr], out[hi, jr]
        blend = (1 - alpha) * e_lo + alpha * e_hi
        out[tr, jr] = np.where(np.isnan(e_lo), e_hi, np.where(np.isnan(e_hi), e_lo, blend))
        q_lo, q_hi = quality[lo, jr], quality[hi, jr]
        q_blend = (1 - alpha[:, 0]) * q_lo + alpha[:, 0] * q_hi
        quality[tr, jr] = np.where(np.isnan(q_lo), q_hi, np.where(np.isnan(q_hi), q_lo, q_blend))
    return out, quality


def _bridge_samples(
    positions, observed, t, i, last, following, donors, donor_w, noise2: float
) -> tuple[np.ndarray, np.ndarray]:
    """(s, 3) two-border rigid estimates of the missing samples (t, i) and (s,) the blended
    guides: (donor residual + ``noise2``) x lever-arm dilution."""
    d = donors[i]  # (s, k)
    filled = np.nan_to_num(positions)
    estimates, valid, guides = [], [], []
    for border in (last[t, i], following[t, i]):
        has = border >= 0
        r = np.where(has, border, 0)
        w = donor_w[i] * observed[t[:, None], d] * observed[r[:, None], d] * has[:, None]
        moved, ok, residual, dilution = weighted_kabsch_apply(
            filled[r[:, None], d], filled[t[:, None], d], w, filled[r, i]
        )
        estimates.append(moved)
        valid.append(ok & has)
        guides.append(np.nan_to_num((residual + noise2) * dilution))
    (e_before, e_after), (v_before, v_after) = estimates, valid
    b, a = last[t, i].astype(float), following[t, i].astype(float)
    with np.errstate(invalid="ignore", divide="ignore"):
        alpha = np.where(v_before & v_after, (t - b) / (a - b), np.where(v_after, 1.0, 0.0))
    estimate = (1 - alpha)[:, None] * np.nan_to_num(e_before) + alpha[:, None] * np.nan_to_num(e_after)
    guide = (1 - alpha) * guides[0] + alpha * guides[1]
    none = ~(v_before | v_after)
    estimate[none] = np.nan
    guide[none] = np.nan
    return estimate, guide
