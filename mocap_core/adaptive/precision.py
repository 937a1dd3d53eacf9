"""The Gaussian pose model's conditionals and MAP EM in precision form: the same results as
the covariance form (tested equal to a direct EM over frames), at a fraction of the cost
when few markers are missing.

For x ~ N(mu, C) with precision P = C^-1, the missing block given the observed one is

    x_m | x_o ~ N(mu_m - P_mm^-1 P_mo (x_o - mu_o), P_mm^-1),

so each missing pattern costs one solve of its *missing* block (3 x missing markers, 15-60
coordinates) after one inversion of C per EM iteration, instead of a solve of its observed
block (about 100 coordinates): the cost of a pattern falls with the cube of that ratio.
Patterns with as many missing coordinates are solved as one stacked batch, so that an EM
iteration costs a few array operations per batch rather than a dozen per pattern.
"""

from __future__ import annotations

import numpy as np

from mocap_core.kernels.gaussian import GaussianModel, precision_matrix
from mocap_core.kernels.subspace import pattern_groups

# patterns solved together, sharing one stack of (observed x observed) scatters: caps memory
BATCH_PATTERNS = 64


def _batches(stats: list, d: int) -> list[dict]:
    """Patterns with as many missing coordinates stacked into batches of index arrays and
    sufficient statistics, with the flat positions their blocks add into (d, d)."""
    by_size: dict[int, list] = {}
    for item in stats:
        by_size.setdefault(int((~item[0]).sum()), []).append(item)
    batches = []
    for same in by_size.values():
        for at in range(0, len(same), BATCH_PATTERNS):
            observed, counts, sums, scatters = zip(*same[at : at + BATCH_PATTERNS], strict=True)
            m_idx = np.stack([np.flatnonzero(~o) for o in observed])
            o_idx = np.stack([np.flatnonzero(o) for o in observed])
            to_mo = m_idx[:, :, None] * d + o_idx[:, None, :]
            to_om = o_idx[:, :, None] * d + m_idx[:, None, :]
            to_mm = m_idx[:, :, None] * d + m_idx[:, None, :]
            flat = np.concatenate([to_mo.ravel(), to_om.ravel(), to_mm.ravel()])
            batch = {"m": m_idx, "o": o_idx, "count": np.array(counts, dtype=float), "flat": flat}
            # views of ``flat`` for gathering the precision's blocks: faster than 2-D fancy indexing
            batch |= {"mo": flat[: to_mo.size].reshape(to_mo.shape), "mm": flat[-to_mm.size :].reshape(to_mm.shape)}
            batches.append(batch | {"s_o": np.stack(sums), "s_oo": np.stack(scatters)})
    return batches


def _expected_moments(batch: dict, mu: np.ndarray, precision: np.ndarray, d: int) -> tuple[np.ndarray, np.ndarray]:
    """The batch's expected sums (d,) and second moments (d, d) of its missing coordinates
    (with their cross terms) under the current model, added over its patterns."""
    m_idx, o_idx, count = batch["m"], batch["o"], batch["count"]
    flat_precision = precision.ravel()
    cond = precision_matrix(flat_precision.take(batch["mm"]))
    gain_t = -cond @ flat_precision.take(batch["mo"])  # (p, m, o)
    offset = mu[m_idx] - np.einsum("pmo,po->pm", gain_t, mu[o_idx])
    g_s = np.einsum("pmo,po->pm", gain_t, batch["s_o"])
    s_oo_gain = batch["s_oo"] @ gain_t.transpose(0, 2, 1)  # (p, o, m)
    cross = s_oo_gain + batch["s_o"][:, :, None] * offset[:, None, :]
    block_mm = (
        gain_t @ s_oo_gain
        + g_s[:, :, None] * offset[:, None, :]
        + offset[:, :, None] * g_s[:, None, :]
        + count[:, None, None] * (offset[:, :, None] * offset[:, None, :] + cond)
    )
    total = np.bincount(m_idx.ravel(), (g_s + count[:, None] * offset).ravel(), minlength=d)
    values = np.concatenate([cross.transpose(0, 2, 1).ravel(), cross.ravel(), block_mm.ravel()])
    second = np.bincount(batch["flat"], values, minlength=d * d).reshape(d, d)
    return total, second


def fit_gaussian_map(
    data: np.ndarray,
    prior: GaussianModel,
    prior_frames: float,
    mean_prior_frames: float = 1.0,
    n_iterations: int = 10,
    groups=None,
    start: GaussianModel | None = None,
    accelerated: bool = False,
) -> GaussianModel:
    """EM for the MAP Gaussian of ``data`` (NaN where missing) under a conjugate prior worth
    ``prior_frames`` frames of covariance and ``mean_prior_frames`` frames of mean, on
    per-pattern sufficient statistics (observed sums and scatter, fixed across iterations), from ``start``
    (default: the prior); ``accelerated``: the ``n_iterations`` steps in SQUAREM cycles (``_squarem``)."""
    n, d = data.shape
    if groups is None:
        groups = pattern_groups(np.isnan(data))
    # the observed blocks' sums and scatters do not change between iterations: summed once
    base_total = np.zeros(d)
    base_second = np.zeros((d, d))
    stats = []
    for observed, rows in groups:
        o_idx = np.flatnonzero(observed)
        x = data[np.ix_(rows, o_idx)]
        s_o, s_oo = x.sum(axis=0), x.T @ x
        base_total[o_idx] += s_o
        base_second[np.ix_(o_idx, o_idx)] += s_oo
        if not observed.all():
            stats.append((observed, len(rows), s_o, s_oo))
    model = prior if start is None else start
    nothing_seen = [count for observed, count, _, _ in stats if not observed.any()]
    batches = _batches([item for item in stats if item[0].any()], d)

    def em_step(model: GaussianModel) -> GaussianModel:
        mu, cov = model.mean, model.covariance
        precision = precision_matrix(cov)
        total = base_total.copy()
        second = base_second.copy()
        for count in nothing_seen:  # frames with nothing observed: the model's own moments
            total += count * mu
            second += count * (np.outer(mu, mu) + cov)
        for batch in batches:
            batch_total, batch_second = _expected_moments(batch, mu, precision, d)
            total += batch_total
            second += batch_second
        mean = (total + mean_prior_frames * prior.mean) / (n + mean_prior_frames)
        scatter = second - np.outer(mean, total) - np.outer(total, mean) + n * np.outer(mean, mean)
        covariance = (scatter + prior_frames * prior.covariance) / (n + prior_frames)
        return GaussianModel(mean=mean, covariance=0.5 * (covariance + covariance.T))

    if not accelerated:
        for _ in range(n_iterations):
            model = em_step(model)
        return model
    return _squarem(em_step, model, n_iterations)


def _squarem(em_step, model: GaussianModel, n_steps: int) -> GaussianModel:
    """``n_steps`` EM steps in cycles of three (Varadhan & Roland 2008, SQUAREM, scheme S3):
    two steps, a step length from their differences, an extrapolation along them, and one
    step from there; the step length is halved back towards the plain second step while the
    extrapolated covariance is not positive definite."""
    d = len(model.mean)

    def flat(m: GaussianModel) -> np.ndarray:
        return np.concatenate([m.mean, m.covariance.ravel()])

    def unflat(x: np.ndarray) -> GaussianModel:
        cov = x[d:].reshape(d, d)
        return GaussianModel(mean=x[:d], covariance=0.5 * (cov + cov.T))

    left = n_steps
    while left >= 3:
        first = em_step(model)
        second = em_step(first)
        x0, x1, x2 = flat(model), flat(first), flat(second)
        r, v = x1 - x0, x2 - 2 * x1 + x0
        alpha = -np.sqrt((r @ r) / max(float(v @ v), 1e-300))
        alpha = min(alpha, -1.0)  # -1 is the plain second step
        jumped = unflat(x0 - 2 * alpha * r + alpha**2 * v)
        while alpha < -1.0 and not _positive_definite(jumped.covariance):
            alpha = min((alpha - 1.0) / 2.0, -1.0)  # halfway back towards the second step
            jumped = unflat(x0 - 2 * alpha * r + alpha**2 * v)
        model = em_step(jumped)
        left -= 3
    for _ in range(left):
        model = em_step(model)
    return model


def _positive_definite(matrix: np.ndarray) -> bool:
    if not np.isfinite(matrix).all():  # Cholesky passes NaN through without raising
        return False
    try:
        np.linalg.cholesky(matrix)
    except np.linalg.LinAlgError:
        return False
    return True
