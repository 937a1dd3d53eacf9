"""The adaptive filler's members: each makes its own estimate of every missing sample.

A member has a ``name`` (as in ``AdaptiveFiller(members=...)`` and docs/method.md), says
whether it ``needs_gaussian`` (the take's Gaussian, fitted first in every pass) and gives
``estimate(filler, context) -> (estimate, guide or None)``: (frames, markers, 3) positions
(NaN where it has none) and (frames, markers) a per-sample guide to its error variance. A
member that needs no Gaussian can start before it; ``inline`` members run on the calling
thread, the others on a helper. ``MEMBERS`` holds them in the order of the combination,
the Gaussian first. A new member is one class here and one line in ``MEMBERS``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from mocap_core.adaptive.barycentric import barycentric_fill
from mocap_core.adaptive.precision import fit_gaussian_map
from mocap_core.fillers.parameters import parse_name_list
from mocap_core.fillers.trial_pca import TrialPCAFiller
from mocap_core.kernels.body_frame import to_world
from mocap_core.kernels.continuity import bridge_factor, correct_borders
from mocap_core.kernels.gaussian import conditional
from mocap_core.kernels.placement import place_unseen
from mocap_core.kernels.rigid import rigid_bridge
from mocap_core.kernels.subspace import pattern_groups
from mocap_core.take import Take

if TYPE_CHECKING:
    from mocap_core.adaptive.filler import AdaptiveFiller


@dataclass(frozen=True)
class GaussianEstimate:
    """The take's Gaussian in one pass: its estimate (NaN where observed), model std and model."""

    world: np.ndarray  # (frames, markers, 3)
    std: np.ndarray  # (frames, markers)
    model: object  # the fitted pose model; None where no frame had enough markers


@dataclass(frozen=True)
class PassContext:
    """What a member sees in one pass."""

    take: Take
    spread: np.ndarray | None  # ``kernels.rigid.distance_spread`` of the take, for the donor choice
    wanted: np.ndarray | None  # (frames, markers) samples needed (a validation pass); None: all
    gaussian: GaussianEstimate | None = None  # set for the members that need it


def fit_gaussian(filler: AdaptiveFiller, take: Take, start=None) -> GaussianEstimate:
    """The take's Gaussian in one pass (EM from ``start``, a model, if given): its estimate in world
    coordinates, its std from the model, and the model."""
    body, frames, enough = filler._body_poses(take)
    n, m = take.n_frames, take.n_markers
    rows = np.flatnonzero(enough)
    model = None
    if len(rows) == n:  # every frame: no copies of the (frames, coordinates) arrays (a long take's peak)
        estimate, variance, model = _gaussian_rows(filler, body, take.observed, start)
    else:
        estimate, variance = np.full_like(body, np.nan), np.full_like(body, np.nan)
        if len(rows):
            estimate[rows], variance[rows], model = _gaussian_rows(filler, body[rows], take.observed[rows], start)
    del body
    world = to_world(estimate.reshape(n, m, 3), frames)
    del estimate
    world[take.observed] = np.nan
    std = filler.std_inflation * np.sqrt(variance.reshape(n, m, 3).mean(axis=2))
    if filler.border_correction:
        std = std * np.sqrt(bridge_factor(take.observed, filler.residual_time_s * take.frame_rate))
    return GaussianEstimate(world, std, model)


def _gaussian_rows(filler: AdaptiveFiller, body: np.ndarray, observed: np.ndarray, start=None):
    """The take's Gaussian on the frames ``body`` (with their ``observed``): its estimate with
    the border continuity, variance, and model."""
    completed, var, model = _take_gaussian(filler, body, start)
    share = filler.border_max_missing_share if filler.border_correction else None
    completed, scale = correct_borders(body, completed, model, observed, share)
    return completed, var * scale, model


def _take_gaussian(filler: AdaptiveFiller, body: np.ndarray, start=None) -> tuple[np.ndarray, np.ndarray, object]:
    """Conditional estimates from the take's MAP Gaussian, fitted from the prior, or for ``warm_em_iterations``
    from ``start`` (the validation take's model: the same take with more samples hidden, already close)."""
    groups, model = pattern_groups(np.isnan(body)), filler.body_space_.pose_prior
    if filler.use_take_statistics:
        iterations = filler.n_em_iterations if start is None else filler.warm_em_iterations
        kw = dict(n_iterations=iterations, groups=groups, start=start, accelerated=filler.accelerated_em)
        model = fit_gaussian_map(body, model, filler.prior_frames, **kw)
    completed, variance, _ = conditional(body, model, groups)
    return completed, variance, model


Estimate = tuple[np.ndarray, np.ndarray | None]


class Member:
    name: ClassVar[str]
    needs_gaussian: ClassVar[bool] = False
    inline: ClassVar[bool] = False  # run on the calling thread (cheap, or holds the GIL anyway)
    uses_spread: ClassVar[bool] = False  # needs ``PassContext.spread``
    overrides_gaussian: ClassVar[bool] = False  # without self-validation, its estimate replaces the Gaussian's

    def available(self, filler: AdaptiveFiller) -> bool:
        """Whether the filler's model can feed this member."""
        return True

    def estimate(self, filler: AdaptiveFiller, context: PassContext) -> Estimate:
        raise NotImplementedError


class Gaussian(Member):
    """The take's full-covariance Gaussian of body-frame poses; its guide is its model variance."""

    name = "gaussian"
    needs_gaussian = True
    inline = True

    def estimate(self, filler: AdaptiveFiller, context: PassContext) -> Estimate:
        return context.gaussian.world, context.gaussian.std**2


class Affine(Member):
    """The fixed-weight affine combination of the most rigid seen partners (``adaptive.barycentric``)."""

    name = "affine"
    needs_gaussian = True
    inline = True
    uses_spread = True

    def estimate(self, filler: AdaptiveFiller, context: PassContext) -> Estimate:
        model = context.gaussian.model
        if model is None:
            return np.full(context.take.positions.shape, np.nan), None
        positions, donors, spread = context.take.positions, filler.barycentric_donors, context.spread
        return barycentric_fill(positions, model, donors, spread=spread, wanted=context.wanted)


class Rigid(Member):
    """Rigid bridging from each gap border by the most rigid partners (``kernels.rigid``)."""

    name = "rigid"
    uses_spread = True
    overrides_gaussian = True

    def estimate(self, filler: AdaptiveFiller, context: PassContext) -> Estimate:
        take = context.take
        step = max(1, round(filler.rigid_step_s * take.frame_rate))
        return rigid_bridge(take.positions, filler.n_donors, spread=context.spread, step=step, wanted=context.wanted)


class Prior(Member):
    """The trained model's global PCA, for what the take cannot say; no guide."""

    name = "prior"

    def available(self, filler: AdaptiveFiller) -> bool:
        return hasattr(filler.prior_model, "as_global_pca")

    def estimate(self, filler: AdaptiveFiller, context: PassContext) -> Estimate:
        return filler.prior_model.as_global_pca().fill(context.take).take.positions, None


class TakePCA(Member):
    """The take-only PCA, its iterations started from the Gaussian's estimate; no guide."""

    name = "take-pca"
    needs_gaussian = True

    def estimate(self, filler: AdaptiveFiller, context: PassContext) -> Estimate:
        pca = TrialPCAFiller(n_iterations=filler.take_pca_iterations, fallback_min_weight=filler.take_pca_min_weight)
        return pca.fit().fill(context.take, start=context.gaussian.world).take.positions, None


class Placement(Member):
    """Markers the take never shows, placed where the training takes wear them (``kernels.placement``)."""

    name = "placement"

    def available(self, filler: AdaptiveFiller) -> bool:
        return filler.body_space_.placements is not None

    def estimate(self, filler: AdaptiveFiller, context: PassContext) -> Estimate:
        return place_unseen(context.take.positions, filler.body_space_.placements)


MEMBERS: tuple[Member, ...] = (Gaussian(), Affine(), Rigid(), Prior(), TakePCA(), Placement())
MEMBER_NAMES: tuple[str, ...] = tuple(member.name for member in MEMBERS)


def members_named(names: tuple[str, ...] | list[str] | str) -> tuple[Member, ...]:
    """The members ``names`` (or their text form ``"gaussian,rigid"``) in ``MEMBERS`` order; the
    Gaussian must be one of them."""
    names = parse_name_list(names) if isinstance(names, str) else tuple(names)
    unknown = sorted(set(names) - set(MEMBER_NAMES))
    if unknown:
        raise ValueError(f"adaptive: unknown member(s) {', '.join(unknown)}; choose from {', '.join(MEMBER_NAMES)}")
    if MEMBERS[0].name not in names:
        raise ValueError(f"adaptive: members must include {MEMBERS[0].name!r} (the other members stand on it)")
    return tuple(member for member in MEMBERS if member.name in names)


def members_without(*names: str) -> tuple[str, ...]:
    """Every member's name but ``names`` (for ablations)."""
    members_named([MEMBERS[0].name, *names])  # unknown names fail here
    return tuple(name for name in MEMBER_NAMES if name not in names)
