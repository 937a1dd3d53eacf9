"""The subject-adaptive filler (docs/method.md): named members estimate every missing sample,
combined by their errors measured on the take itself; spline for very short gaps; a standard
deviation for every filled sample."""

from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import Executor

import numpy as np
from sklearn.utils.validation import check_is_fitted

from mocap_core.adaptive.combination import final_combination, validation_error_model
from mocap_core.adaptive.members import MEMBER_NAMES, Member, PassContext, fit_gaussian, members_named
from mocap_core.adaptive.passes import (
    InlineExecutor,
    PendingPass,
    executor_for,
    held_estimate,
    held_samples,
)
from mocap_core.adaptive.radius import limited_fill
from mocap_core.adaptive.validation import ValidationPlan, validation_plan
from mocap_core.fillers.body_space import BodyPoseFiller
from mocap_core.fillers.interpolation import spline_on_short_gaps
from mocap_core.kernels.blas import one_blas_thread
from mocap_core.kernels.rigid import distance_spread
from mocap_core.result import FillResult
from mocap_core.take import Take

# Longer takes run their passes on one thread: overlapped, a pass's largest steps (the Gaussian's
# EM, take PCA) run at once and the peak grows past 1.5 GB at 100,000 frames (1.3 GB on one thread)
OVERLAP_MAX_FRAMES = 60_000


class AdaptiveFiller(BodyPoseFiller):
    """The subject-adaptive filler: named members estimate every missing sample, combined by
    their errors measured on the take itself (docs/method.md); gaps of at most ``short_gap_s``
    by cubic spline; a standard deviation (mm) for every filled sample.

    The settings marked *ablation* switch a stage off for ``benchmarks/ablation.py``; the
    defaults are the product.

    Parameters
    ----------
    prior_model : BodyPoseFiller or None, default None
        A trained filler whose body space (marker set, body frame, pose Gaussian, placements)
        this filler shares; its global PCA is the ``prior`` member. None: ``fit`` trains one.
    members : tuple of str, default ("gaussian", "affine", "rigid", "prior", "take-pca", "placement")
        The members to run (``adaptive.members.MEMBER_NAMES``; text form ``"gaussian,rigid"``);
        they run in that order whatever the order given, and must include ``"gaussian"``.
    prior_frames : float, default 1000.0
        Weight of the trained pose Gaussian as a conjugate prior of the take's, in frames.
    n_em_iterations : int, default 20
        EM steps of the take's Gaussian from the prior (the validation pass).
    use_take_statistics : bool, default True
        Ablation: fit the Gaussian to the take (False: the trained prior as it is).
    border_correction : bool, default True
        Ablation: border continuity of the Gaussian (residuals at the gap borders carried
        across the gap) and its std shrunk near the borders.
    border_max_missing_share : float, default 0.3
        No border continuity in frames where more than this share of the markers is missing.
    short_gap_s : float, default 0.1
        Gaps of at most this many seconds are filled by cubic spline (0: none).
    residual_time_s : float, default 0.5
        Time constant, in seconds, of the Gaussian's std growing from a gap border into the gap.
    std_inflation : float, default 1.6
        Factor of the Gaussian's model std: its guide, and the std where no error model
        combines the members.
    n_donors : int, default 6
        Partners of the ``rigid`` member (markers whose distance to the gapped one varies least).
    rigid_step_s : float, default 1/30
        The ``rigid`` member fits its rigid motion every this many seconds of a gap and
        interpolates between (at least every frame).
    self_validation : bool, default True
        Ablation: combine the members by their errors on hidden observed samples (False: the
        Gaussian, with ``rigid`` where it has an estimate).
    validation_prior_gaps : float, default 1.0
        Pseudo gaps that shrink each marker's error factor towards 1.
    calibration : {"shares", "geometric", "in-sample", "cross-fitted"}, default "shares"
        How the combined variance is calibrated on the validation errors
        (``adaptive.calibration``).
    spread_guide : bool, default True
        Ablation: scale each gap's variance by how much the members disagree there.
    robust_gap_weights : bool, default True
        Ablation: a member far from the others over a real gap loses weight there.
    warm_em_iterations : int, default 40
        EM steps of the real pass's Gaussian, started from the validation pass's model.
    accelerated_em : bool, default True
        Ablation: EM steps as SQUAREM cycles (False: plain EM).
    error_guides : bool, default True
        Ablation: members' per-sample guides to their errors enter the error model.
    take_pca_iterations : int, default 3
        Iterations of the ``take-pca`` member, started from the Gaussian's estimate.
    take_pca_min_weight : float, default 0.01
        The ``take-pca`` member leaves out coordinates whose distance weight is below this.
    barycentric_donors : int, default 6
        Partners of the ``affine`` member.
    gap_probes : bool, default True
        Ablation: hide the nearest seen marker over each real gap, so the members are also
        measured where and when the gap is.
    probe_max_missing_share : float, default 0.35
        A probe is placed only while its frames keep at least ``1 -`` this share of the markers.
    probe_prior_gaps : float, default 1.0
        Pseudo gaps that shrink each probe's gap factor towards 1.
    validation_frames : int or None, default None
        Self-validation on every k-th frame of a longer take, so that at most this many
        frames remain (at least 100); None: on every frame.
    border_offset_s : float, default 0.25
        Time constant, in seconds, over which each member's offset at a gap border decays
        into the gap (0: off).
    max_std_mm : float or None, default None
        Filled samples whose std exceeds this many mm are left missing; None: all kept.
    max_r95_mm : float or None, default None
        The same for the 95 % radius (``adaptive.radius``).
    min_observed_markers : int, default 4
        Frames with fewer observed markers are left missing.
    n_threads : int, default 2
        Threads of one fill (the passes overlap on helpers; the fills are identical for any count);
        takes of more than ``OVERLAP_MAX_FRAMES`` (60,000) frames run on one, to bound the memory.
    """

    method = "adaptive"

    def __init__(
        self,
        prior_model: BodyPoseFiller | None = None,
        members: tuple[str, ...] = MEMBER_NAMES,
        prior_frames: float = 1000.0,
        n_em_iterations: int = 20,
        use_take_statistics: bool = True,
        border_correction: bool = True,
        border_max_missing_share: float = 0.3,
        short_gap_s: float = 0.1,
        residual_time_s: float = 0.5,
        std_inflation: float = 1.6,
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
        take_pca_iterations: int = 3,
        take_pca_min_weight: float = 0.01,
        barycentric_donors: int = 6,
        gap_probes: bool = True,
        probe_max_missing_share: float = 0.35,
        probe_prior_gaps: float = 1.0,
        validation_frames: int | None = None,
        border_offset_s: float = 0.25,
        max_std_mm: float | None = None,
        max_r95_mm: float | None = None,
        min_observed_markers: int = 4,
        n_threads: int = 2,
    ):
        self.prior_model = prior_model
        self.members = members
        self.prior_frames = prior_frames
        self.n_em_iterations = n_em_iterations
        self.use_take_statistics = use_take_statistics
        self.border_correction = border_correction
        self.border_max_missing_share = border_max_missing_share
        self.short_gap_s = short_gap_s
        self.residual_time_s = residual_time_s
        self.std_inflation = std_inflation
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
        self.take_pca_iterations = take_pca_iterations
        self.take_pca_min_weight = take_pca_min_weight
        self.barycentric_donors = barycentric_donors
        self.gap_probes = gap_probes
        self.probe_max_missing_share = probe_max_missing_share
        self.probe_prior_gaps = probe_prior_gaps
        self.validation_frames = validation_frames
        self.border_offset_s = border_offset_s
        self.max_std_mm = max_std_mm
        self.max_r95_mm = max_r95_mm
        self.min_observed_markers = min_observed_markers
        self.n_threads = n_threads

    def fit(self, takes: Sequence[Take] = ()) -> AdaptiveFiller:
        """Learn the body space and prior from ``takes``, or, with a fitted ``prior_model``
        (any trained filler of this package), share that model's body space."""
        members_named(self.members)
        if self.prior_model is not None:
            self.body_space_ = self.prior_model.body_space_
        else:
            self._fit_body_space(takes)
        return self

    def fill(self, take: Take) -> FillResult:
        check_is_fitted(self, "body_space_")
        # small matrices: a multi-threaded BLAS only adds overhead (4x slower on 2 busy cores)
        with one_blas_thread():
            world, std, factor = self._combined(take)
        world = spline_on_short_gaps(take, world, self.short_gap_s * take.frame_rate)
        return limited_fill(take, world, std, factor, self.method, self.max_std_mm, self.max_r95_mm)

    def active_members(self) -> tuple[Member, ...]:
        """The members switched on (``members``) that the model can feed, the Gaussian first."""
        return tuple(member for member in members_named(self.members) if member.available(self))

    def _combined(self, take: Take) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The combined estimate, std and 95 % radius factor (``adaptive.radius``) of every missing sample."""
        members = self.active_members()
        spread = distance_spread(take.positions) if any(m.uses_spread for m in members) else None
        if not (self.self_validation and len(members) > 1):
            return *self._unvalidated(take, members, spread), np.full(take.observed.shape, np.nan)
        # Self-validation: hide samples in gaps like the take's own (and probes of its gaps),
        # measure every member there, combine by the measured errors; the take's EM starts
        # from the validation take's model, which never sees the samples it is scored on.
        plan = validation_plan(take, self)
        with executor_for(self._threads_for(take)) as pool:  # the passes overlap on helper threads
            real_early = self._start_early(members, take, spread, pool)  # first: the helpers are free till then
            checked = self._start_pass(members, plan.check.with_missing(plan.hidden), spread, pool, wanted=plan.hidden)
            never_seen = self._start_never_seen_pass(members, take, plan, spread, pool)
            real = self._start_pass(members, take, spread, pool, checked.model, early=real_early)
            n_gaps = int(plan.real_gaps.max()) + 1
            seen_model, factors = validation_error_model(self, plan.check, plan.hidden, checked, plan.probed, n_gaps)
            del checked  # its take and estimates: no longer needed
            unseen_model = seen_model
            if never_seen is not None:
                unseen = validation_error_model(self, plan.check, plan.proxies, never_seen, robust=False)[0]
                unseen_model = unseen or seen_model
            del never_seen
            result = real.result(self.error_guides)
            del real
            return final_combination(take, result, plan, seen_model, unseen_model, factors, pool)

    def _unvalidated(self, take: Take, members, spread) -> tuple[np.ndarray, np.ndarray]:
        """Without self-validation: the Gaussian, overridden where a member so marked has an estimate."""
        with executor_for(self._threads_for(take)) as pool:
            result = self._start_pass(members, take, spread, pool).result(self.error_guides)
        world = result.estimates[0]
        for member, estimate in zip(members, result.estimates, strict=True):
            if member.overrides_gaussian:
                world = np.where(np.isnan(estimate), world, estimate)
        return result.dense(world), result.std

    def _threads_for(self, take: Take) -> int:
        """``n_threads``, or 1 for a take longer than ``OVERLAP_MAX_FRAMES``."""
        return self.n_threads if take.n_frames <= OVERLAP_MAX_FRAMES else min(self.n_threads, 1)

    def _start_early(self, members, take: Take, spread, pool: Executor, wanted=None, held=None) -> dict:
        """Start on ``pool`` the members that need no Gaussian, each kept at the ``held`` samples
        (``passes.held_samples``, found here if None)."""
        context = PassContext(take, spread, wanted)
        held = held_samples(take.observed, wanted) if held is None else held
        return {m.name: pool.submit(held_estimate, m, self, context, *held) for m in members if not m.needs_gaussian}

    def _start_pass(self, members, take: Take, spread, pool: Executor, start=None, early=None, wanted=None):
        """Start every member on ``take``: ``early`` (``_start_early``, started here if None), the
        Gaussian (EM from ``start``) here, then the members that need it (``inline`` ones here)."""
        held = held_samples(take.observed, wanted)
        started = dict(self._start_early(members, take, spread, pool, wanted, held) if early is None else early)
        gaussian = fit_gaussian(self, take, start)
        context = PassContext(take, spread, wanted, gaussian)
        later = [m for m in members if m.needs_gaussian]
        for member in sorted(later, key=lambda m: m.inline):  # the helper's work first
            on = InlineExecutor() if member.inline else pool
            started[member.name] = on.submit(held_estimate, member, self, context, *held)
        offset = self.border_offset_s * take.frame_rate if self.border_offset_s > 0 else None
        futures = {m.name: started[m.name] for m in members}
        return PendingPass(take, gaussian.model, gaussian.std, futures, held, offset)

    def _start_never_seen_pass(self, members, take: Take, plan: ValidationPlan, spread, pool) -> PendingPass | None:
        """The pass for markers the take never shows: their nearest seen markers hidden for the whole
        validation take (None without never-seen markers, or with too few seen ones)."""
        if plan.proxies is None or (take.observed.any(axis=0)).sum() <= self.min_observed_markers:
            return None
        return self._start_pass(members, plan.check.with_missing(plan.proxies), spread, pool, wanted=plan.proxies)
