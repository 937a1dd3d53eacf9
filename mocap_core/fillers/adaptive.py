"""The subject-adaptive filler: five estimators of every missing sample (the take's own pose
Gaussian, affine combinations of near markers, rigid bridging from the take's near-rigid
marker neighbourhoods, the trained model's estimate, the take-only PCA of Gløersen &
Federolf) combined by their errors measured on the take itself; spline for very short gaps;
a standard deviation for every filled sample.

1. Gaussian estimator. Poses go to the body frame (as for Liu & McMillan). A full-covariance
   Gaussian of the take's poses is fitted by EM with its missing samples handled exactly (no
   frame need be complete; ``kernels.precision``); the trained model's mean and covariance
   are a conjugate prior worth ``prior_frames`` frames, so a short or sparsely observed take
   leans on training while a long take speaks for itself. Each missing sample gets its
   conditional mean given the observed markers of its frame. Continuity: at the observed
   frames bordering each gap the same estimate is made as if the marker were missing there;
   the residuals on both sides are interpolated across the gap and added (not in frames
   with more than ``border_max_missing_share`` of the markers missing, where LOSO found them
   misleading). Its model std: the conditional one, scaled by how much the model understates
   its errors at the border samples, shrunk near the borders as for a random-walk residual
   pinned there (``residual_time_s``), times ``std_inflation``.
2. Rigid bridging (``kernels.rigid``): each marker's ``n_donors`` markers whose distance to it
   varies least over the take (head band, pelvis, shoe, ...) carry it across the gap by the
   weighted least-squares rigid motion from each gap border, blended in time: what Vicon's
   and Qualisys' rigid-body fill do, with the clusters learnt from the take.
3. The trained model's own estimate (``prior_estimator``: the prior model's global PCA of the
   training poses), a member that generalises across subjects where the take says little.
4. Affine combinations (``barycentric_estimator``, ``kernels.barycentric``): each missing
   marker as the fixed-weight affine combination of its ``barycentric_donors`` nearest seen
   markers that best fits the take's Gaussian; exact for markers on one rigid body, and free
   of the body frame (whose own markers, the shoulders, the Gaussian estimates worst).
5. The take-only PCA (``take_pca_estimator``: ``TrialPCAFiller`` with its defaults, R2 where
   the take has complete frames, the per-marker weighted PCA where it has none).
6. Self-validation (``kernels.ensemble``, after Tits et al. 2018): the take's own gap pattern,
   shifted in time, hides observed samples; the estimators fill that validation take; their
   errors, binned by distance from the gap borders, per marker and against each estimator's
   per-sample guide (the Gaussian's model variance, the donors' rigidity residual), give an
   error model; the estimates are combined with the minimum-variance weights of the measured
   error covariance, and the reported std is the combination's, calibrated on the validation
   errors. The take's EM starts from the validation take's model (``warm_em_iterations``).
   Without self-validation, rigid bridging overrides the Gaussian where it has an estimate.
   Markers never observed in the take have no validation samples and no rigid estimate: their
   error model is measured apart, by hiding for the whole take the seen marker nearest to
   each of them (in the trained mean pose).
7. Gaps of at most ``short_gap_s`` are filled by cubic spline, which wins on very short gaps.

Switches for the ablation: ``use_take_statistics``, ``border_correction``, ``rigid_bridging``,
``self_validation``, ``error_guides``, ``prior_estimator``, ``barycentric_estimator``,
``take_pca_estimator``; benchmarks/ablation.py measures each.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from threadpoolctl import threadpool_limits

from mocap_core.fillers.body_space import BodyPoseFiller
from mocap_core.fillers.interpolation import SplineInterpolationFiller
from mocap_core.fillers.trial_pca import TrialPCAFiller
from mocap_core.kernels.barycentric import barycentric_fill
from mocap_core.kernels.body_frame import to_world
from mocap_core.kernels.ensemble import distance_bins, fit_error_model, gap_ids, validation_mask
from mocap_core.kernels.gaussian import conditional
from mocap_core.kernels.precision import fit_gaussian_map
from mocap_core.kernels.rigid import distance_spread, rigid_bridge
from mocap_core.kernels.subspace import pattern_groups
from mocap_core.result import FillResult, merge_estimate
from mocap_core.take import Take, gap_runs


def border_samples(observed: np.ndarray) -> np.ndarray:
    """(frames, markers) True at observed samples right before or after a gap."""
    missing = ~observed
    before = np.zeros_like(observed)
    after = np.zeros_like(observed)
    before[:-1] = observed[:-1] & missing[1:]
    after[1:] = observed[1:] & missing[:-1]
    return before | after


def border_distances(observed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(frames, markers) frames since the last and until the next observed sample of each
    marker (inf where there is none)."""
    n = observed.shape[0]
    frames = np.arange(n, dtype=np.float64)[:, None]
    last = np.where(observed, frames, -np.inf)
    last = np.maximum.accumulate(last, axis=0)
    following = np.where(observed, frames, np.inf)
    following = np.minimum.accumulate(following[::-1], axis=0)[::-1]
    return frames - last, following - frames


def bridge_factor(observed: np.ndarray, time_constant_frames: float) -> np.ndarray:
    """Share of the model's variance left after border continuity: a residual that drifts
    like a random walk with ``time_constant_frames``, pinned at the observed borders."""
    since, until = border_distances(observed)
    with np.errstate(invalid="ignore", divide="ignore"):
        pinned = np.where(np.isinf(since) | np.isinf(until), np.minimum(since, until), since * until / (since + until))
    return np.where(observed, 0.0, np.clip(pinned / time_constant_frames, 0.0, 1.0))


def interpolate_residuals(residual: np.ndarray, border: np.ndarray, missing: np.ndarray) -> np.ndarray:
    """Per marker, interpolate the (frames, markers, 3) border residuals across the gaps
    (nearest value at the ends of the take); zero where a marker has no border sample."""
    out = np.zeros_like(residual)
    frames = np.arange(residual.shape[0])
    for marker in np.flatnonzero(missing.any(axis=0) & border.any(axis=0)):
        t = frames[border[:, marker]]
        query = frames[missing[:, marker]]
        for axis in range(3):
            out[query, marker, axis] = np.interp(query, t, residual[t, marker, axis])
    return out


class AdaptiveFiller(BodyPoseFiller):
    method = "adaptive"

    def __init__(
        self,
        prior_model: BodyPoseFiller | None = None,
        prior_frames: float = 1000.0,
        n_em_iterations: int = 10,
        use_take_statistics: bool = True,
        border_correction: bool = True,
        border_max_missing_share: float = 0.3,
        short_gap_s: float = 0.1,
        residual_time_s: float = 0.5,
        std_inflation: float = 1.6,
        rigid_bridging: bool = True,
        n_donors: int = 6,
        rigid_step_s: float = 1 / 30,
        self_validation: bool = True,
        validation_prior_gaps: float = 1.0,
        warm_em_iterations: int = 10,
        error_guides: bool = True,
        prior_estimator: bool = True,
        take_pca_estimator: bool = True,
        take_pca_iterations: int = 3,
        barycentric_estimator: bool = True,
        barycentric_donors: int = 6,
        max_std_mm: float | None = None,
        min_observed_markers: int = 4,
    ):
        self.prior_model = prior_model
        self.prior_frames = prior_frames
        self.n_em_iterations = n_em_iterations
        self.use_take_statistics = use_take_statistics
        self.border_correction = border_correction
        self.border_max_missing_share = border_max_missing_share
        self.short_gap_s = short_gap_s
        self.residual_time_s = residual_time_s
        self.std_inflation = std_inflation
        self.rigid_bridging = rigid_bridging
        self.n_donors = n_donors
        self.rigid_step_s = rigid_step_s
        self.self_validation = self_validation
        self.validation_prior_gaps = validation_prior_gaps
        self.warm_em_iterations = warm_em_iterations
        self.error_guides = error_guides
        self.prior_estimator = prior_estimator
        self.take_pca_estimator = take_pca_estimator
        self.take_pca_iterations = take_pca_iterations
        self.barycentric_estimator = barycentric_estimator
        self.barycentric_donors = barycentric_donors
        self.max_std_mm = max_std_mm
        self.min_observed_markers = min_observed_markers

    def fit(self, takes: Sequence[Take] = ()) -> AdaptiveFiller:
        """Learn the body space and prior from ``takes``, or, with a fitted ``prior_model``
        (any trained filler of this package), share that model's body space."""
        if self.prior_model is not None:
            self.body_space_ = self.prior_model.body_space_
        else:
            self._fit_body_space(takes)
        return self

    def _estimate(self, body: np.ndarray, start=None) -> tuple[np.ndarray, np.ndarray, object]:
        """Conditional estimates from the take's MAP Gaussian, fitted from the prior, or for
        ``warm_em_iterations`` from ``start`` (the validation take's model: the same take with
        more samples hidden, already close to the solution)."""
        groups = pattern_groups(np.isnan(body))
        model = self.body_space_.pose_prior
        if self.use_take_statistics:
            iterations = self.n_em_iterations if start is None else self.warm_em_iterations
            model = fit_gaussian_map(
                body, model, self.prior_frames, n_iterations=iterations, groups=groups, start=start
            )
        completed, variance, _ = conditional(body, model, groups)
        return completed, variance, model

    def fill(self, take: Take) -> FillResult:
        if not hasattr(self, "body_space_"):
            self.fit()
        # small matrices: a multi-threaded BLAS only adds overhead (4x slower on 2 busy cores)
        with threadpool_limits(limits=1, user_api="blas"):
            world, std = self._combined(take)
        world = self._short_gaps_by_spline(take, world)
        result = merge_estimate(take, world, self.method)
        std = np.where(result.filled, std, np.nan)
        if self.max_std_mm is not None:
            too_uncertain = result.filled & (std > self.max_std_mm)
            world[too_uncertain] = np.nan
            result = merge_estimate(take, world, self.method)
            std = np.where(result.filled, std, np.nan)
        return FillResult(result.take, result.filled, result.unfilled, self.method, std_mm=std)

    def _estimators(self, take: Take, spread, start=None) -> tuple[np.ndarray, np.ndarray, np.ndarray, object]:
        """(K, frames, markers, 3) estimates of every missing sample by each estimator in
        ``self._members()`` order (NaN where one has none), (K, frames, markers) each one's
        per-sample guide to its error variance (NaN = none), the Gaussian's model std
        (frames, markers) and its fitted pose model (EM from ``start`` if given, see ``_estimate``)."""
        world, std, model = self._gaussian_world(take, start)
        out, guide = [world], [std**2]
        no_guide = np.full(take.observed.shape, np.nan)
        for member in self._members()[1:]:
            if member == "affine":
                estimate, member_guide = np.full(take.positions.shape, np.nan), no_guide
                if model is not None:
                    estimate, member_guide = barycentric_fill(
                        take.positions, model, self.barycentric_donors, spread=spread
                    )
            elif member == "rigid":
                step = max(1, round(self.rigid_step_s * take.frame_rate))
                estimate, member_guide = rigid_bridge(take.positions, n_donors=self.n_donors, spread=spread, step=step)
            elif member == "prior":  # the trained model's estimate, without a guide
                estimate, member_guide = self.prior_model.as_global_pca().fill(take).take.positions, no_guide
            else:  # the take-only PCA, its iterations started from the Gaussian's estimate
                pca = TrialPCAFiller(n_iterations=self.take_pca_iterations)
                estimate, member_guide = pca.fill(take, start=world).take.positions, no_guide
            out.append(np.where(take.observed[..., None], np.nan, estimate))
            guide.append(member_guide)
        guide = np.stack(guide) if self.error_guides else np.full((len(out), *take.observed.shape), np.nan)
        return np.stack(out), guide, std, model

    def _members(self) -> list[str]:
        """The estimators switched on, the Gaussian first."""
        members = ["gaussian"]
        if self.barycentric_estimator:
            members.append("affine")
        if self.rigid_bridging:
            members.append("rigid")
        if self.prior_estimator and hasattr(self.prior_model, "as_global_pca"):
            members.append("prior")
        if self.take_pca_estimator:
            members.append("take-pca")
        return members

    def _combined(self, take: Take) -> tuple[np.ndarray, np.ndarray]:
        spread = distance_spread(take.positions) if self.rigid_bridging or self.barycentric_estimator else None
        members = self._members()
        if not (self.self_validation and len(members) > 1):
            estimates, _, std, _ = self._estimators(take, spread)
            world = estimates[0]
            if "rigid" in members:  # rigid bridging, where it has an estimate, overrides the Gaussian
                rigid = estimates[members.index("rigid")]
                world = np.where(np.isnan(rigid), world, rigid)
            return world, std
        # Self-validation: hide more samples in gaps like the take's own, measure every
        # estimator there, combine by the measured errors. The validation take's pose model never
        # sees the samples it is scored on; the take's own EM starts from it.
        hidden = validation_mask(take.observed)
        check = take.with_missing(hidden)
        checked, checked_guide, _, model = self._estimators(check, spread)
        estimates, guide, std, _ = self._estimators(take, spread, model)
        t, i = np.nonzero(hidden)
        bins = distance_bins(check.observed, take.frame_rate)
        errors = checked[:, t, i] - take.positions[t, i]
        runs = gap_ids(hidden)[t, i]
        errors_model = fit_error_model(
            errors, bins[t, i], i, runs, checked_guide[:, t, i], take.n_markers, self.validation_prior_gaps
        )
        unseen = ~take.observed.any(axis=0)
        unseen_model = self._unseen_error_model(take, spread, unseen) if unseen.any() else None
        world, std = estimates[0].copy(), std.copy()
        bins = distance_bins(take.observed, take.frame_rate)
        for model_, part in ((errors_model, ~unseen), (unseen_model or errors_model, unseen)):
            if model_ is None:
                continue
            t, i = np.nonzero(~take.observed & part[None, :])
            combined, variance = model_.combine(estimates[:, t, i], bins[t, i], i, guide[:, t, i])
            world[t, i] = combined
            std[t, i] = np.where(np.isnan(variance), std[t, i], np.sqrt(variance))
        return world, std

    def _unseen_error_model(self, take: Take, spread, unseen: np.ndarray):
        """Error model for markers the take never shows: measured by hiding, for the whole
        take, the seen marker nearest (in the trained mean pose) to each unseen one."""
        mean = self.body_space_.pose_prior.mean.reshape(take.n_markers, 3)
        distance = np.linalg.norm(mean[:, None] - mean[None, :], axis=2)
        seen = np.flatnonzero(~unseen & (take.observed.sum(axis=0) > 0))
        if len(seen) <= self.min_observed_markers:
            return None
        proxies = np.unique(seen[np.argmin(distance[np.ix_(np.flatnonzero(unseen), seen)], axis=1)])
        hidden = np.zeros_like(take.observed)
        hidden[:, proxies] = take.observed[:, proxies]
        check = take.with_missing(hidden)
        checked, checked_guide, _, _ = self._estimators(check, spread)
        t, i = np.nonzero(hidden)
        errors = checked[:, t, i] - take.positions[t, i]
        bins = distance_bins(check.observed, take.frame_rate)[t, i]
        return fit_error_model(
            errors, bins, i, gap_ids(hidden)[t, i], checked_guide[:, t, i], take.n_markers, self.validation_prior_gaps
        )

    def _gaussian_world(self, take: Take, start=None) -> tuple[np.ndarray, np.ndarray, object]:
        """The Gaussian estimate in world coordinates, its std from the model, and the model."""
        body, frames, enough = self._body_poses(take)
        n, m = take.n_frames, take.n_markers
        estimate = np.full_like(body, np.nan)
        variance = np.full_like(body, np.nan)
        rows = np.flatnonzero(enough)
        model = None
        if len(rows):
            completed, var, model = self._estimate(body[rows], start)
            completed, scale = self._correct_borders(body[rows], completed, model, take.observed[rows])
            estimate[rows], variance[rows] = completed, var * scale
        world = to_world(estimate.reshape(n, m, 3), frames)
        world = np.where(take.observed[..., None], np.nan, world)
        std = self.std_inflation * np.sqrt(variance.reshape(n, m, 3).mean(axis=2))
        if self.border_correction:
            std = std * np.sqrt(bridge_factor(take.observed, self.residual_time_s * take.frame_rate))
        return world, std, model

    def _correct_borders(self, body, completed, model, observed) -> tuple[np.ndarray, float]:
        """Border continuity, and the factor by which the model's variance understates its
        errors on this take, measured on the border samples predicted as if missing."""
        n, m = observed.shape
        border = border_samples(observed)
        if not border.any():
            return completed, 1.0
        rows = np.flatnonzero(border.any(axis=1))  # only frames with a border sample are probed
        probe = body[rows].reshape(len(rows), m, 3).copy()
        probe[border[rows]] = np.nan
        predicted, probe_var, _ = conditional(probe.reshape(len(rows), -1), model)
        residual = np.zeros((n, m, 3))
        residual[rows] = np.where(border[rows][..., None], (body[rows] - predicted).reshape(len(rows), m, 3), 0.0)
        var = probe_var.reshape(len(rows), m, 3)[border[rows]]
        scale = float(np.mean(residual[border] ** 2) / max(float(np.mean(var)), 1e-9))
        scale = max(scale, 1.0)
        if not self.border_correction:
            return completed, scale
        correction = interpolate_residuals(residual, border, ~observed)
        # With many markers missing the border residuals are poor guides (measured by LOSO).
        keep = (~observed).mean(axis=1) <= self.border_max_missing_share
        correction *= keep[:, None, None]
        return completed + correction.reshape(n, -1), scale

    def _short_gaps_by_spline(self, take: Take, world: np.ndarray) -> np.ndarray:
        limit = self.short_gap_s * take.frame_rate
        if limit < 1:
            return world
        short = np.zeros(take.observed.shape, dtype=bool)
        for marker in range(take.n_markers):
            for start, stop in gap_runs(take.observed[:, marker]):
                if stop - start <= limit and start > 0 and stop < take.n_frames:
                    short[start:stop, marker] = True
        if not short.any():
            return world
        spline = SplineInterpolationFiller().fill(take).take.positions
        return np.where(short[..., None], spline, world)
