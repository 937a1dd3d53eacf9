"""Global PCA filler: body-frame poses, one linear model of all training poses.

It is also the first stage of the Liu & McMillan filler.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from sklearn.utils.validation import check_is_fitted

from mocap_core.fillers.body_space import BodyPoseFiller
from mocap_core.kernels.subspace import LinearModel, fit_pca, missing_patterns, solve_missing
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

    def fill(self, take: Take) -> FillResult:
        check_is_fitted(self, "global_model_")
        body, frames, enough = self._body_poses(take)
        filled, solvable = self.global_estimate(body, enough, missing_patterns(np.isnan(body)))
        return self._to_result(take, filled, frames, solvable)


def linear_model_arrays(model: LinearModel, prefix: str) -> dict[str, np.ndarray]:
    return {f"{prefix}mean": model.mean, f"{prefix}components": model.components}


def linear_model_from_arrays(arrays, prefix: str) -> LinearModel:
    return LinearModel(mean=np.asarray(arrays[f"{prefix}mean"]), components=np.asarray(arrays[f"{prefix}components"]))
