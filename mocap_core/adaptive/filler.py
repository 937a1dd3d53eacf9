"""The subject-adaptive filler: six estimators of every missing sample, combined by their errors measured on
the take itself; spline for very short gaps; a standard deviation for every filled sample.

1. Gaussian: poses in the body frame (as for Liu & McMillan); a full-covariance Gaussian of the take's poses fitted by
   EM with the missing samples handled exactly (``adaptive.precision``), the trained model's mean and covariance a
   conjugate prior worth ``prior_frames`` frames; each missing sample gets its conditional mean. Continuity
   (``kernels.continuity``): the same estimate made at the observed gap borders as if missing there; its residuals
   interpolated across the gap and added (not where more than ``border_max_missing_share`` of the markers are
   missing). Model std: the conditional one, scaled by the border residuals, shrunk near the borders
   (``residual_time_s``), times ``std_inflation``.
2. Affine (``barycentric_estimator``, ``adaptive.barycentric``): the fixed-weight affine combination of the
   ``barycentric_donors`` most rigid seen partners that fits the take's Gaussian; exact on a rigid body, no body frame.
3. Rigid bridging (``rigid_bridging``, ``kernels.rigid``): the ``n_donors`` most rigid partners carry the marker
   across the gap by a weighted least-squares rigid motion from each border (as Vicon's, Qualisys' rigid-body fill).
4. The trained model's global PCA (``prior_estimator``), for what the take cannot say.
5. The take-only PCA (``take_pca_estimator``: ``TrialPCAFiller``, its extension started from the Gaussian's estimate
   for ``take_pca_iterations``, without the coordinates whose distance weight is below ``take_pca_min_weight``).
   Markers the take never shows (``placement_estimator``): where the training takes wear them in the frame of three
   partners (``kernels.placement``).
6. Self-validation (``adaptive.ensemble``, after Tits et al. 2018): the take's gap pattern, shifted in time, hides
   observed samples; the estimators' errors there, binned by distance from the gap borders, per marker and against
   each one's per-sample guide, give the minimum-variance combination weights and the calibrated std
   (``calibration``; ``spread_guide``: a per-gap factor from how much the estimators disagree, ``adaptive.calibration``;
   ``robust_gap_weights``: a member far from the others over a real gap loses weight there). The take's EM starts
   from the validation take's model (``warm_em_iterations``; ``accelerated_em``: SQUAREM, ``adaptive.precision``).
   Gap probes (``gap_probes``, ``adaptive.probes``): while a marker is missing, its nearest seen marker (in the
   trained mean pose) is hidden too in the validation take (while frames keep at least ``1 - probe_max_missing_share``
   of the markers); the errors there scale the variances over that very gap (shrunk to 1 with ``probe_prior_gaps``
   pseudo gaps). ``validation_frames`` (default off): self-validation on every k-th frame, at most that many.
   Markers the take never shows get an error model of their own, by hiding for the whole take the seen marker
   nearest to each. Without self-validation, rigid bridging overrides the Gaussian where it has an estimate.
   ``n_threads``: the passes overlap on helper threads (identical fills; ``adaptive.passes``). Every member's
   offset at the gap borders decays into the gap over ``border_offset_s`` (``adaptive.border_offsets``; 0: off).
7. Gaps of at most ``short_gap_s`` by cubic spline, which wins on very short gaps. benchmarks/ablation.py measures
   these switches and ``use_take_statistics``, ``border_correction``, ``error_guides``."""

from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import Executor

import numpy as np
from threadpoolctl import threadpool_limits

from mocap_core.adaptive.barycentric import barycentric_fill
from mocap_core.adaptive.calibration import fit_error_model
from mocap_core.adaptive.ensemble import distance_bins, gap_ids, validation_mask, validation_rows
from mocap_core.adaptive.passes import InlineExecutor, PendingPass, combine_split, executor_for
from mocap_core.adaptive.precision import fit_gaussian_map
from mocap_core.adaptive.probes import gap_factors, gap_probes, mean_pose_distances, unseen_proxies
from mocap_core.fillers.body_space import BodyPoseFiller
from mocap_core.fillers.interpolation import spline_on_short_gaps
from mocap_core.fillers.trial_pca import TrialPCAFiller
from mocap_core.kernels.body_frame import to_world
from mocap_core.kernels.continuity import bridge_factor, correct_borders
from mocap_core.kernels.gaussian import conditional
from mocap_core.kernels.placement import place_unseen
from mocap_core.kernels.rigid import distance_spread, rigid_bridge
from mocap_core.kernels.subspace import pattern_groups
from mocap_core.result import FillResult, merge_estimate
from mocap_core.take import Take


class AdaptiveFiller(BodyPoseFiller):
    method = "adaptive"

    def __init__(
        self,
        prior_model: BodyPoseFiller | None = None,
        prior_frames: float = 1000.0,
        n_em_iterations: int = 20,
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
        calibration: str = "shares",
        spread_guide: bool = True,
        robust_gap_weights: bool = True,
        warm_em_iterations: int = 40,
        accelerated_em: bool = True,
        error_guides: bool = True,
        prior_estimator: bool = True,
        take_pca_estimator: bool = True,
        take_pca_iterations: int = 3,
        take_pca_min_weight: float = 0.01,
        barycentric_estimator: bool = True,
        barycentric_donors: int = 6,
        placement_estimator: bool = True,
        gap_probes: bool = True,
        probe_max_missing_share: float = 0.35,
        probe_prior_gaps: float = 1.0,
        validation_frames: int | None = None,
        border_offset_s: float = 0.25,
        max_std_mm: float | None = None,
        min_observed_markers: int = 4,
        n_threads: int = 2,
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
        self.calibration = calibration
        self.spread_guide = spread_guide
        self.robust_gap_weights = robust_gap_weights
        self.warm_em_iterations = warm_em_iterations
        self.accelerated_em = accelerated_em
        self.error_guides = error_guides
        self.prior_estimator = prior_estimator
        self.take_pca_estimator = take_pca_estimator
        self.take_pca_iterations = take_pca_iterations
        self.take_pca_min_weight = take_pca_min_weight
        self.barycentric_estimator = barycentric_estimator
        self.barycentric_donors = barycentric_donors
        self.placement_estimator = placement_estimator
        self.gap_probes = gap_probes
        self.probe_max_missing_share = probe_max_missing_share
        self.probe_prior_gaps = probe_prior_gaps
        self.validation_frames = validation_frames
        self.border_offset_s = border_offset_s
        self.max_std_mm = max_std_mm
        self.min_observed_markers = min_observed_markers
        self.n_threads = n_threads

    def fit(self, takes: Sequence[Take] = ()) -> AdaptiveFiller:
        """Learn the body space and prior from ``takes``, or, with a fitted ``prior_model``
        (any trained filler of this package), share that model's body space."""
        if self.prior_model is not None:
            self.body_space_ = self.prior_model.body_space_
        else:
            self._fit_body_space(takes)
        return self

    def _estimate(self, body: np.ndarray, start=None) -> tuple[np.ndarray, np.ndarray, object]:
        """Conditional estimates from the take's MAP Gaussian, fitted from the prior, or for ``warm_em_iterations``
        from ``start`` (the validation take's model: the same take with more samples hidden, already close)."""
        groups, model = pattern_groups(np.isnan(body)), self.body_space_.pose_prior
        if self.use_take_statistics:
            iterations = self.n_em_iterations if start is None else self.warm_em_iterations
            kw = dict(n_iterations=iterations, groups=groups, start=start, accelerated=self.accelerated_em)
            model = fit_gaussian_map(body, model, self.prior_frames, **kw)
        completed, variance, _ = conditional(body, model, groups)
        return completed, variance, model

    def fill(self, take: Take) -> FillResult:
        if not hasattr(self, "body_space_"):
            self.fit()
        # small matrices: a multi-threaded BLAS only adds overhead (4x slower on 2 busy cores)
        with threadpool_limits(limits=1, user_api="blas"):
            world, std = self._combined(take)
        world = spline_on_short_gaps(take, world, self.short_gap_s * take.frame_rate)
        result = merge_estimate(take, world, self.method)
        std = np.where(result.filled, std, np.nan)
        if self.max_std_mm is not None:
            world[result.filled & (std > self.max_std_mm)] = np.nan
            result = merge_estimate(take, world, self.method)
            std = np.where(result.filled, std, np.nan)
        return FillResult(result.take, result.filled, result.unfilled, self.method, std_mm=std)

    def _side_members(self, take: Take, spread, pool: Executor, wanted=None) -> dict:
        """Start on ``pool`` the members needing no Gaussian: rigid (gaps with ``wanted`` samples), prior, placement."""
        members, others = self._members(), {}
        if "rigid" in members:
            kw = dict(spread=spread, step=max(1, round(self.rigid_step_s * take.frame_rate)), wanted=wanted)
            others["rigid"] = pool.submit(rigid_bridge, take.positions, self.n_donors, **kw)
        if "prior" in members:  # the trained model's estimate, without a guide
            others["prior"] = pool.submit(lambda: (self.prior_model.as_global_pca().fill(take).take.positions, None))
        if "placement" in members:
            others["placement"] = pool.submit(place_unseen, take.positions, self.body_space_.placements)
        return others

    def _start_pass(self, take: Take, spread, pool: Executor, start=None, side=None, wanted=None) -> PendingPass:
        """Start each member of ``self._members()`` on ``take``: ``side`` (``_side_members``, started here if None),
        the Gaussian (EM from ``start``, ``_estimate``) and affine (gaps with ``wanted``) here, take PCA on ``pool``."""
        members = self._members()
        others = dict(self._side_members(take, spread, pool, wanted) if side is None else side)
        world, std, model = self._gaussian_world(take, start)
        if "take-pca" in members:  # the take-only PCA, its iterations started from the Gaussian's estimate
            pca = TrialPCAFiller(n_iterations=self.take_pca_iterations, fallback_min_weight=self.take_pca_min_weight)
            others["take-pca"] = pool.submit(lambda: (pca.fill(take, start=world).take.positions, None))
        if "affine" in members:
            fill = (np.full(take.positions.shape, np.nan), None)
            if model is not None:
                fill = barycentric_fill(take.positions, model, self.barycentric_donors, spread=spread, wanted=wanted)
            others["affine"] = InlineExecutor().submit(lambda: fill)
        offset = self.border_offset_s * take.frame_rate if self.border_offset_s > 0 else None
        return PendingPass(take, world, std, model, [others[m] for m in members[1:]], offset)

    def _members(self) -> list[str]:
        """The estimators switched on, the Gaussian first."""
        switched_on = {"affine": self.barycentric_estimator, "rigid": self.rigid_bridging}
        switched_on["prior"] = self.prior_estimator and hasattr(self.prior_model, "as_global_pca")
        switched_on["take-pca"] = self.take_pca_estimator
        switched_on["placement"] = self.placement_estimator and self.body_space_.placements is not None
        return ["gaussian", *(name for name, on in switched_on.items() if on)]

    def _combined(self, take: Take) -> tuple[np.ndarray, np.ndarray]:
        spread = distance_spread(take.positions) if self.rigid_bridging or self.barycentric_estimator else None
        members = self._members()
        if not (self.self_validation and len(members) > 1):
            with executor_for(self.n_threads) as pool:
                estimates, _, std, _ = self._start_pass(take, spread, pool).result(self.error_guides)
            world = estimates[0]
            if "rigid" in members:  # rigid bridging, where it has an estimate, overrides the Gaussian
                world = np.where(np.isnan(rigid := estimates[members.index("rigid")]), world, rigid)
            return world, std
        # Self-validation: hide samples in gaps like the take's own (and probes of its gaps),
        # measure every estimator there, combine by the measured errors; the take's EM starts
        # from the validation take's model, which never sees the samples it is scored on.
        rows, real_gaps = validation_rows(take.n_frames, self.validation_frames), gap_ids(~take.observed)
        check = take if rows == slice(None) else take.every_kth_frame(rows.step)
        hidden, probed = validation_mask(check.observed), None
        distance = mean_pose_distances(self.body_space_.pose_prior.mean)
        if self.gap_probes:
            min_frames, share = int(self.short_gap_s * check.frame_rate) + 1, self.probe_max_missing_share
            observed = check.observed
            probes, probed = gap_probes(observed, observed & ~hidden, distance, min_frames, share, real_gaps[rows])
            hidden = hidden | probes
        unseen = ~take.observed.any(axis=0)
        with executor_for(self.n_threads) as pool:  # the passes overlap on helper threads
            real_side = self._side_members(take, spread, pool)  # first: the helpers are free until a Gaussian is done
            checked = self._start_pass(check.with_missing(hidden), spread, pool, wanted=hidden)
            proxies = unseen_proxies(check.observed, distance) if unseen.any() else None
            proxied = None
            if proxies is not None and (~unseen).sum() > self.min_observed_markers:
                proxied = self._start_pass(check.with_missing(proxies), spread, pool, wanted=proxies)
            real = self._start_pass(take, spread, pool, checked.model, side=real_side)
            n_gaps = int(real_gaps.max()) + 1
            errors_model, factors = self._validated(check, hidden, checked, probed, n_gaps)
            unseen_model = errors_model
            if proxied is not None:
                unseen_model = self._validated(check, proxies, proxied, robust=False)[0] or errors_model
            estimates, guide, std, _ = real.result(self.error_guides)
            world, std = estimates[0].copy(), std.copy()
            bins = distance_bins(take.observed, take.frame_rate)
            for model_, part in ((errors_model, ~unseen), (unseen_model, unseen)):
                if model_ is None:
                    continue
                t, i = np.nonzero(~take.observed & part[None, :])
                scale = None if factors is None else factors[:, real_gaps[t, i]]
                args = estimates[:, t, i], bins[t, i], i, guide[:, t, i], scale, real_gaps[t, i]
                combined, variance = combine_split(pool, model_, *args)
                world[t, i] = combined
                std[t, i] = np.where(np.isnan(variance), std[t, i], np.sqrt(variance))
        return world, std

    def _validated(self, take: Take, hidden, checked: PendingPass, probed=None, n_gaps: int = 0, robust=True):
        """The estimators' error model measured on ``hidden`` observed samples of ``take`` filled by ``checked``
        (None without any); with ``probed`` (``adaptive.probes.gap_probes``), the factors of the ``n_gaps`` real
        gaps. ``robust``: False for never-seen markers, whose one gap is the whole take (measured worse there)."""
        estimates, checked_guide, _, _ = checked.result(self.error_guides)
        t, i = np.nonzero(hidden)
        errors = estimates[:, t, i] - take.positions[t, i]
        bins = distance_bins(checked.take.observed, take.frame_rate)[t, i]
        runs, guide = gap_ids(hidden)[t, i], checked_guide[:, t, i]
        prior_gaps = self.validation_prior_gaps
        calibrated = None if probed is None else probed[t, i] < 0  # probes' frames are the harder ones
        options = self.calibration, calibrated, self.spread_guide, self.robust_gap_weights and robust
        errors_model = fit_error_model(errors, bins, i, runs, guide, take.n_markers, prior_gaps, *options)
        if probed is None or errors_model is None:
            return errors_model, None
        p = probed[t, i] >= 0
        args = errors[:, p], bins[p], i[p], guide[:, p], probed[t, i][p], n_gaps, self.probe_prior_gaps
        return errors_model, gap_factors(errors_model, *args)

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
            share = self.border_max_missing_share if self.border_correction else None
            completed, scale = correct_borders(body[rows], completed, model, take.observed[rows], share)
            estimate[rows], variance[rows] = completed, var * scale
        world = to_world(estimate.reshape(n, m, 3), frames)
        world = np.where(take.observed[..., None], np.nan, world)
        std = self.std_inflation * np.sqrt(variance.reshape(n, m, 3).mean(axis=2))
        if self.border_correction:
            std = std * np.sqrt(bridge_factor(take.observed, self.residual_time_s * take.frame_rate))
        return world, std, model
