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
        """Rebuild from saved arrays, checking every shape against the marker set."""
        dim = 3 * len(marker_set)
        template_index = np.asarray(arrays["template_index"], dtype=np.int64)
        template = np.asarray(arrays["template"], dtype=np.float64)
        mean = np.asarray(arrays["pose_mean"], dtype=np.float64)
        covariance = np.asarray(arrays["pose_covariance"], dtype=np.float64)
        if mean.shape != (dim,) or covariance.shape != (dim, dim):
            raise ValueError(f"pose prior shaped {mean.shape}/{covariance.shape}, marker set needs ({dim},)")
        in_range = np.all((template_index >= 0) & (template_index < len(marker_set)))
        if template.shape != (len(template_index), 3) or not in_range:
            raise ValueError("torso template does not match the marker set")
        if not (np.isfinite(mean).all() and np.isfinite(covariance).all() and np.isfinite(template).all()):
            raise ValueError("pose prior or template holds non-finite values")
        prior = GaussianModel(mean, covariance)
        placements = _placements_from_arrays(arrays, len(marker_set))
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


def _placements_from_arrays(arrays, n_markers: int) -> Placements | None:
    """The saved placements, checked against the marker set; None in models saved without them."""
    if "placement_refs" not in arrays:
        return None
    refs = np.asarray(arrays["placement_refs"])
    local = np.asarray(arrays["placement_local"], dtype=np.float64)
    spread = np.asarray(arrays["placement_spread"], dtype=np.float64)
    shapes_match = local.shape == refs.shape and spread.shape == refs.shape[:2]
    if refs.dtype.kind not in "iu" or refs.ndim != 3 or refs.shape[::2] != (n_markers, 3) or not shapes_match:
        raise ValueError("marker placements do not match the marker set")
    if not (((refs >= -1) & (refs < n_markers)).all() and np.isfinite(local).all() and not np.isnan(spread).any()):
        raise ValueError("marker placements hold markers out of range or non-finite positions")
    take_local = None
    if "placement_take_local" in arrays:  # older models: the plain mean placement
        take_local = np.asarray(arrays["placement_take_local"], dtype=np.float64)
        shape = take_local.shape
        if len(shape) != 4 or shape[1] != n_markers or not 0 < shape[2] <= refs.shape[1] or shape[3] != 3:
            raise ValueError("per-take marker placements do not match the marker set")
        if np.isinf(take_local).any():  # NaN: a take without that triple
            raise ValueError("per-take marker placements hold infinite positions")
    return Placements(refs=refs.astype(np.int64), local=local, spread=spread, take_local=take_local)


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
