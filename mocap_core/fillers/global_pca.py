"""Global PCA filler: body-frame poses, one linear model of all training poses.

It is also the first stage of the Liu & McMillan filler.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from sklearn.utils.validation import check_is_fitted

from mocap_core.fillers.body_space import BodyPoseFiller, BodySpace
from mocap_core.io import model_checks as checks
from mocap_core.kernels.blas import one_blas_thread
from mocap_core.kernels.subspace import LinearModel, fit_pca, missing_patterns, solve_missing
from mocap_core.markerset import MarkerSet
from mocap_core.result import FillResult
from mocap_core.take import Take


class GlobalPCAFiller(BodyPoseFiller):
    """Least-squares fill from one PCA of all training poses in the body frame.

    Parameters
    ----------
    global_variance : float, default 0.99
        Share of the training poses' variance the PCA keeps.
    min_observed_markers : int, default 4
        Frames with fewer observed markers are left missing.
    """

    method = "global-pca"
    FILL_TIME_PARAMS = ("min_observed_markers",)

    def __init__(self, global_variance: float = 0.99, min_observed_markers: int = 4):
        self.global_variance = global_variance
        self.min_observed_markers = min_observed_markers

    @one_blas_thread()
    def fit(self, takes: Sequence[Take]) -> GlobalPCAFiller:
        per_take = self._fit_body_space(takes)
        self.global_model_ = fit_pca(np.concatenate([p for p, _ in per_take]), variance=self.global_variance)
        return self

    def global_estimate(self, body: np.ndarray, solvable: np.ndarray, groups: list) -> tuple[np.ndarray, np.ndarray]:
        """Global least-squares fill of body poses; returns them and the rows it could solve."""
        filled, unsolved = solve_missing(
            body, self.global_model_, 3 * self.min_observed_markers, groups=groups, select=solvable
        )
        return filled, solvable & ~unsolved

    def as_global_pca(self) -> GlobalPCAFiller:
        """The global stage alone, sharing this model's fitted state."""
        out = GlobalPCAFiller(self.global_variance, self.min_observed_markers)
        out.body_space_, out.global_model_ = self.body_space_, self.global_model_
        return out

    @one_blas_thread()
    def fill(self, take: Take) -> FillResult:
        check_is_fitted(self, "global_model_")
        body, frames, enough = self._body_poses(take)
        filled, solvable = self.global_estimate(body, enough, missing_patterns(np.isnan(body)))
        return self._to_result(take, filled, frames, solvable)

    def to_arrays(self) -> dict[str, np.ndarray]:
        """The fitted state as named arrays, as a model directory stores it."""
        return self.body_space_.to_arrays() | linear_model_arrays(self.global_model_, "global_")

    def model_summary(self) -> dict[str, int]:
        return {"global_components": self.global_model_.n_components}

    @classmethod
    def from_arrays(
        cls,
        arrays: Mapping[str, np.ndarray],
        params: Mapping[str, object],
        marker_set: MarkerSet,
        training_files: Sequence[dict],
        n_training_frames: int,
    ) -> GlobalPCAFiller:
        """The fitted filler ``to_arrays`` saved, with ``params`` (typed), every value checked;
        ``ValueError`` names the first that fails."""
        model = cls(**params)
        model.check_hyper_parameters(len(marker_set))
        model._restore(arrays, marker_set, training_files, n_training_frames)
        return model

    def check_hyper_parameters(self, n_markers: int) -> None:
        """Raise ``ValueError`` naming the first hyper-parameter out of its range."""
        params = self.get_params()
        checks.open_range(self.method, params, "global_variance", 0.0, 1.0)
        checks.in_range(self.method, params, "min_observed_markers", 1, n_markers, integer=True)

    def _restore(self, arrays, marker_set: MarkerSet, training_files: Sequence[dict], n_training_frames: int) -> None:
        self.body_space_ = BodySpace.from_arrays(arrays, marker_set, training_files, n_training_frames)
        dim = self.body_space_.dimension
        self.global_model_ = linear_model_from_arrays(arrays, "global_", "global model", dim, dim)


def linear_model_arrays(model: LinearModel, prefix: str) -> dict[str, np.ndarray]:
    return {f"{prefix}mean": model.mean, f"{prefix}components": model.components}


def linear_model_from_arrays(arrays, prefix: str, name: str, dim: int, max_components: int) -> LinearModel:
    """The model ``linear_model_arrays`` saved, checked against ``dim`` coordinates."""
    model = LinearModel(mean=np.asarray(arrays[f"{prefix}mean"]), components=np.asarray(arrays[f"{prefix}components"]))
    model.validate(name, dim, max_components, checks.MAX_POSITION_MM)
    return model
