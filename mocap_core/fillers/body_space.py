"""The fitted body space every trained filler shares, and the filler base built on it.

A ``BodySpace`` holds what training learns about the body frame: the marker set, the torso
template used to place the frame when C7 or a shoulder is missing, where the training
poses came from, and the Gaussian of the training poses (mean, covariance floored by
1 mm^2), which is the global PCA's mean and the adaptive filler's prior. Trained fillers
hold one in ``body_space_``; a filler built on another's training shares the same object.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from sklearn.base import BaseEstimator

from mocap_core.io import model_checks as checks
from mocap_core.kernels.blas import one_blas_thread
from mocap_core.kernels.body_frame import BodyFrames, direct_frames, estimate_frames, to_body, to_world
from mocap_core.kernels.gaussian import GaussianModel
from mocap_core.kernels.placement import Placements, fit_placements, with_subject
from mocap_core.markerset import LEFT_SHOULDER, ORIGIN_MARKER, RIGHT_SHOULDER, MarkerSet
from mocap_core.result import FillResult, merge_estimate
from mocap_core.take import Take

_N_TEMPLATE_MARKERS = 8


def common_marker_set(takes: Sequence[Take]) -> MarkerSet:
    if not takes:
        raise ValueError("training needs at least one take")
    marker_set = takes[0].marker_set
    for take in takes[1:]:
        if take.marker_set.labels != marker_set.labels:
            raise ValueError(f"{take.name}: marker set differs from {takes[0].name}")
    if not marker_set.has_body_frame_markers():
        raise ValueError(
            f"marker set {marker_set.name!r} lacks {ORIGIN_MARKER}, {LEFT_SHOULDER} or {RIGHT_SHOULDER}, "
            "which define the body frame"
        )
    return marker_set


def complete_body_poses(take: Take) -> tuple[np.ndarray, np.ndarray]:
    """Body-frame poses (n, 3m) of the frames where every marker is observed, and their indices."""
    frames = direct_frames(take.positions, take.marker_set)
    complete = take.observed.all(axis=1) & frames.known
    index = np.flatnonzero(complete)
    sub = BodyFrames(origin=frames.origin[index], heading=frames.heading[index])
    return to_body(take.positions[index], sub).reshape(len(index), -1), index


def training_covariance(poses: np.ndarray) -> np.ndarray:
    """Covariance of complete training poses, floored by 1 mm^2 so it is always invertible."""
    return np.cov(poses, rowvar=False) + np.eye(poses.shape[1])


@dataclass(frozen=True)
class BodySpace:
    marker_set: MarkerSet
    template_index: np.ndarray  # (k,) markers whose mean body positions place the frame
    template: np.ndarray  # (k, 3) their mean body-frame positions
    pose_prior: GaussianModel  # training poses: mean (3m,), covariance (3m, 3m)
    training_files: tuple[dict, ...]
    n_training_frames: int
    placements: Placements | None = None  # where the training takes wear each marker (None: older models)

    @classmethod
    def fit(cls, takes: Sequence[Take]) -> tuple[BodySpace, list[tuple[np.ndarray, np.ndarray]]]:
        """Learn the space from ``takes``; also returns each take's complete body poses with
        their frame indices, which every trainer needs next."""
        marker_set = common_marker_set(takes)
        per_take = [complete_body_poses(t) for t in takes]
        stacked = np.concatenate([p for p, _ in per_take]) if per_take else np.empty((0, 3 * len(marker_set)))
        if len(stacked) < 10:
            raise ValueError(f"training takes have only {len(stacked)} fully observed frames (need 10 or more)")
        markers = stacked.reshape(len(stacked), -1, 3)
        spread = markers.std(axis=0).sum(axis=1)
        must = [marker_set.index(m) for m in (ORIGIN_MARKER, LEFT_SHOULDER, RIGHT_SHOULDER)]
        ranked = [int(i) for i in np.argsort(spread, kind="stable") if int(i) not in must]
        template_index = np.asarray(sorted(must + ranked[: _N_TEMPLATE_MARKERS - 3]), dtype=np.int64)
        space = cls(
            marker_set=marker_set,
            template_index=template_index,
            template=markers.mean(axis=0)[template_index],
            pose_prior=GaussianModel(mean=stacked.mean(axis=0), covariance=training_covariance(stacked)),
            training_files=tuple(
                {"name": t.name, "path": t.source_path, "sha256": t.sha256, "frames": t.n_frames} for t in takes
            ),
            n_training_frames=len(stacked),
            placements=fit_placements(takes),
        )
        return space, per_take

    @property
    def dimension(self) -> int:
        return 3 * len(self.marker_set)

    def to_arrays(self) -> dict[str, np.ndarray]:
        arrays = {
            "template_index": self.template_index,
            "template": self.template,
            "pose_mean": self.pose_prior.mean,
            "pose_covariance": self.pose_prior.covariance,
        }
        if self.placements is not None:
            p = self.placements
            arrays |= {"placement_refs": p.refs, "placement_local": p.local, "placement_spread": p.spread}
            if p.take_local is not None:
                arrays["placement_take_local"] = p.take_local
        return arrays

    @classmethod
    def from_arrays(cls, arrays, marker_set: MarkerSet, training_files: Sequence[dict], n_frames: int) -> BodySpace:
        """Rebuild from saved arrays, checking every one (``ValueError`` naming the first that
        fails): shapes against the marker set, positions finite and within 10 m, the covariance
        symmetric with the 1 mm^2 floor training gives it."""
        n_markers, dim = len(marker_set), 3 * len(marker_set)
        template_index = checks.indices("template_index", arrays["template_index"], 0, n_markers)
        checks.shaped("template_index", template_index, (None,))
        frame_markers = [marker_set.index(m) for m in (ORIGIN_MARKER, LEFT_SHOULDER, RIGHT_SHOULDER)]
        if len(set(template_index.tolist())) != len(template_index) or not set(frame_markers) <= set(template_index):
            raise ValueError("template_index repeats a marker or lacks a body-frame marker")
        template = checks.numeric("template", arrays["template"], "f").astype(np.float64)
        checks.positions("template", checks.shaped("template", template, (len(template_index), 3)))
        mean = checks.numeric("pose_mean", arrays["pose_mean"], "f").astype(np.float64)
        checks.positions("pose_mean", checks.shaped("pose_mean", mean, (dim,)))
        covariance = checks.numeric("pose_covariance", arrays["pose_covariance"], "f").astype(np.float64)
        checks.shaped("pose_covariance", covariance, (dim, dim))
        checks.finite("pose_covariance", covariance, checks.MAX_POSITION_MM**2)
        checks.covariance("pose_covariance", covariance, floor=0.5)  # training adds 1 mm^2
        prior = GaussianModel(mean, covariance)
        placements = _placements_from_arrays(arrays, n_markers, len(training_files))
        return cls(marker_set, template_index, template, prior, tuple(training_files), n_frames, placements)

    def check_take(self, take: Take) -> None:
        if take.marker_set.labels != self.marker_set.labels:
            raise ValueError(f"{take.name}: marker set {take.marker_set.name!r} does not match the model's")

    def body_poses(self, take: Take, min_observed_markers: int) -> tuple[np.ndarray, BodyFrames, np.ndarray]:
        """(frames, 3m) body poses with NaN where missing, the frames, and which frames have
        enough observed markers to solve."""
        self.check_take(take)
        frames = estimate_frames(take.positions, take.marker_set, self.template_index, self.template)
        body = to_body(take.positions, frames).reshape(take.n_frames, -1)
        enough = (take.observed.sum(axis=1) >= min_observed_markers) & frames.known
        return body, frames, enough


def _placements_from_arrays(arrays, n_markers: int, n_takes: int) -> Placements | None:
    """The saved placements, checked against the marker set; None in models saved without them."""
    if "placement_refs" not in arrays:
        return None
    refs = checks.indices("marker placements (placement_refs)", arrays["placement_refs"], -1, n_markers)
    checks.shaped("marker placements (placement_refs)", refs, (n_markers, None, 3))
    n_triples = refs.shape[1]
    local = checks.numeric("placement_local", arrays["placement_local"], "f").astype(np.float64)
    checks.positions("placement_local", checks.shaped("placement_local", local, (n_markers, n_triples, 3)))
    spread = checks.numeric("placement_spread", arrays["placement_spread"], "f").astype(np.float64)
    checks.shaped("placement_spread", spread, (n_markers, n_triples))
    valid = (refs >= 0).all(axis=2)
    if n_triples == 0 or ((refs >= 0).any(axis=2) & ~valid).any() or (np.diff(valid.astype(np.int8), axis=1) > 0).any():
        raise ValueError("placement_refs mix missing and present partners, or list a triple after a missing one")
    own = np.arange(n_markers)[:, None, None]
    ordered = np.sort(refs, axis=2)
    if (valid[..., None] & (refs == own)).any() or (valid & (np.diff(ordered, axis=2) == 0).any(axis=2)).any():
        raise ValueError("placement_refs place a marker by itself or by a repeated partner")
    checks.finite("placement_spread of the listed triples", spread[valid], checks.MAX_POSITION_MM**2)
    listed = np.where(valid, spread, np.inf)
    if (spread[valid] < -1e-6).any() or (np.diff(listed, axis=1)[valid[:, 1:]] < 0).any():
        raise ValueError("placement_spread is negative or not most consistent first")
    take_local = None
    if "placement_take_local" in arrays:  # older models: the plain mean placement
        take_local = checks.numeric("placement_take_local", arrays["placement_take_local"], "f").astype(np.float64)
        checks.shaped("placement_take_local", take_local, (n_takes, n_markers, None, 3))
        if not 0 < take_local.shape[2] <= n_triples:
            raise ValueError("placement_take_local keeps more triples than placement_refs lists")
        if np.isinf(take_local).any():
            raise ValueError("per-take marker placements hold infinite positions")
        checks.positions("placement_take_local", take_local, allow_nan=True)  # NaN: a take without that triple
    return Placements(refs=refs, local=local, spread=spread, take_local=take_local)


class BodyPoseFiller(BaseEstimator):
    """Base of the trained fillers: a fitted ``body_space_`` and the world/body round trip."""

    method = ""
    min_observed_markers = 4

    @property
    def marker_set_(self) -> MarkerSet:
        return self.body_space_.marker_set

    @property
    def n_training_frames_(self) -> int:
        return self.body_space_.n_training_frames

    @property
    def training_files_(self) -> list[dict]:
        return list(self.body_space_.training_files)

    @one_blas_thread()
    def for_subject(self, takes: Sequence[Take]) -> BodyPoseFiller:
        """A copy of this fitted filler that places a marker a take never shows where ``takes``
        (other takes of the same subject, such as the session's static trial) wear it, instead of
        where the training subjects do; markers ``takes`` never show keep the training's placement."""
        filler = copy.copy(self)
        if not hasattr(filler, "body_space_"):
            if getattr(filler, "prior_model", None) is None:
                raise ValueError(f"{type(self).__name__} is not fitted: fit it before for_subject")
            filler.fit()  # shares the prior model's body space
        if not takes:
            raise ValueError("for_subject needs at least one take of the subject")
        for take in takes:
            filler.body_space_.check_take(take)
            if not take.observed.any():
                raise ValueError(f"{take.name}: no marker is observed in any frame")
        own = fit_placements(takes)
        base = filler.body_space_.placements
        placements = own if base is None else with_subject(base, own)
        filler.body_space_ = dataclasses.replace(filler.body_space_, placements=placements)
        return filler

    @one_blas_thread()
    def _fit_body_space(self, takes: Sequence[Take]) -> list[tuple[np.ndarray, np.ndarray]]:
        self.body_space_, per_take = BodySpace.fit(takes)
        return per_take

    def _body_poses(self, take: Take) -> tuple[np.ndarray, BodyFrames, np.ndarray]:
        return self.body_space_.body_poses(take, self.min_observed_markers)

    def _to_result(self, take: Take, body: np.ndarray, frames: BodyFrames, solvable: np.ndarray) -> FillResult:
        body = np.where(solvable[:, None], body, np.nan)
        world = to_world(body.reshape(take.n_frames, -1, 3), frames)
        return merge_estimate(take, world, self.method)
