"""The piecewise-linear filler of Liu & McMillan (2006).

Training: global PCA, PPCA segmentation of every take, a feature per segment, divisive
2-means clustering within a distance tolerance, a local PCA per cluster, and a random
forest from full body-frame poses to the cluster. Filling: the global estimate completes
each pose, the forest picks a local model per frame, and the local least-squares estimates
of the models chosen over the current and previous ``history`` frames are mixed with weight
r_i / (h + 1), r_i being how often model i was chosen in that window.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np
from sklearn.ensemble import RandomForestClassifier
from sklearn.utils.validation import check_is_fitted

from mocap_core.fillers.body_space import complete_body_poses
from mocap_core.fillers.global_pca import GlobalPCAFiller, linear_model_arrays, linear_model_from_arrays
from mocap_core.io import model_checks as checks
from mocap_core.kernels.blas import one_blas_thread
from mocap_core.kernels.forest import ForestArrays
from mocap_core.kernels.hierarchy import check_hierarchy, divisive_two_means, segment_feature
from mocap_core.kernels.segmentation import ppca_segment
from mocap_core.kernels.subspace import fit_pca, missing_patterns, solve_missing
from mocap_core.markerset import MarkerSet
from mocap_core.result import FillResult
from mocap_core.take import Take


def _contiguous_runs(index: np.ndarray) -> list[np.ndarray]:
    """Split sorted frame indices into runs of consecutive frames."""
    if len(index) == 0:
        return []
    return np.split(index, np.flatnonzero(np.diff(index) > 1) + 1)


def mixture_weights(labels: np.ndarray, n_models: int, history: int) -> np.ndarray:
    """(frames, models) weights r_i / (h + 1) over the current and previous ``history`` frames.

    Frames with label -1 (no model) do not vote; near the start of a take, or next to such
    frames, the weights are normalised by the number of voting frames in the window.
    """
    votes = np.zeros((len(labels) + 1, n_models))
    valid = labels >= 0
    votes[1:][np.flatnonzero(valid), labels[valid]] = 1.0
    cum = np.cumsum(votes, axis=0)
    t = np.arange(len(labels))
    start = np.maximum(t - history, 0)
    counts = cum[t + 1] - cum[start]
    total = counts.sum(axis=1, keepdims=True)
    return np.divide(counts, total, out=np.zeros_like(counts), where=total > 0)


class LiuMcMillanFiller(GlobalPCAFiller):
    """Liu & McMillan (2006): a global PCA fill, then local PCA models of single-behaviour
    segments, chosen per frame by a random forest and mixed over recent frames.

    Defaults follow the paper (e = 15 local components, h = 20) and, for the segmentation,
    Barbič et al. (2004): a 150-frame window moved by 10 frames.

    Parameters
    ----------
    global_variance : float, default 0.99
        Share of the training poses' variance the global PCA keeps.
    n_local_components : int, default 15
        Components of each local PCA (e).
    history : int, default 20
        Frames before the current one whose chosen local models are mixed in (h).
    segment_window : int, default 150
        Window of the PPCA segmentation, in frames.
    segment_step : int, default 10
        Step of that window, in frames.
    segment_variance : float, default 0.9
        Share of a window's variance its PPCA keeps.
    segment_threshold : float, default 3.0
        A segment ends where the Mahalanobis distance rises this many standard deviations
        above its earlier rises.
    cluster_tolerance : float, default 800.0
        Divisive 2-means splits segment clusters until each cluster's radius is within this
        (in the segment feature's units, mm).
    min_cluster_frames : int, default 300
        A split that would leave a cluster with fewer frames is not made.
    n_trees : int, default 20
        Trees of the random forest that picks each frame's local model.
    min_samples_leaf : int, default 2
        Smallest leaf of those trees, in poses.
    min_observed_markers : int, default 4
        Frames with fewer observed markers are left missing.
    seed : int, default 0
        Seed of the clustering and the forest.
    """

    method = "liu2006"
    FILL_TIME_PARAMS = ("history", "min_observed_markers")
    # The hyper-parameters each cached training stage depends on.
    SEGMENTATION_PARAMS = ("segment_window", "segment_step", "segment_variance", "segment_threshold")
    FOREST_PARAMS = (
        *SEGMENTATION_PARAMS,
        *("cluster_tolerance", "min_cluster_frames", "n_trees", "min_samples_leaf", "seed"),
    )

    def __init__(
        self,
        global_variance: float = 0.99,
        n_local_components: int = 15,
        history: int = 20,
        segment_window: int = 150,
        segment_step: int = 10,
        segment_variance: float = 0.90,
        segment_threshold: float = 3.0,
        cluster_tolerance: float = 800.0,
        min_cluster_frames: int = 300,
        n_trees: int = 20,
        min_samples_leaf: int = 2,
        min_observed_markers: int = 4,
        seed: int = 0,
    ):
        self.global_variance = global_variance
        self.n_local_components = n_local_components
        self.history = history
        self.segment_window = segment_window
        self.segment_step = segment_step
        self.segment_variance = segment_variance
        self.segment_threshold = segment_threshold
        self.cluster_tolerance = cluster_tolerance
        self.min_cluster_frames = min_cluster_frames
        self.n_trees = n_trees
        self.min_samples_leaf = min_samples_leaf
        self.min_observed_markers = min_observed_markers
        self.seed = seed

    def segment(self, poses: np.ndarray, index: np.ndarray) -> list[np.ndarray]:
        """Segments (arrays of rows of ``poses``) of one take's complete frames; a gap in the
        take always ends a segment."""
        segments = []
        offset = 0
        for run in _contiguous_runs(index):
            block = poses[offset : offset + len(run)]
            for start, stop in ppca_segment(
                block, self.segment_window, self.segment_step, self.segment_variance, self.segment_threshold
            ):
                segments.append(np.arange(offset + start, offset + stop))
            offset += len(run)
        return segments

    def segment_take(self, take: Take) -> list[tuple[int, int]]:
        """PPCA segments of one take, as (start, stop) rows of its complete body poses."""
        poses, index = complete_body_poses(take)
        return [(int(rows[0]), int(rows[-1]) + 1) for rows in self.segment(poses, index)]

    @one_blas_thread()
    def fit(
        self,
        takes: Sequence[Take],
        segments: Sequence[list[tuple[int, int]]] | None = None,
        forest: ForestArrays | None = None,
    ) -> LiuMcMillanFiller:
        """Train on ``takes``. ``segments`` (one list per take, from ``segment_take``) and a
        ``forest`` (from ``fit_forest`` on the same data) may be given, as a pipeline that
        caches those stages does; otherwise they are computed here."""
        per_take = self._fit_body_space(takes)
        all_poses = np.concatenate([p for p, _ in per_take])
        self.global_model_ = fit_pca(all_poses, variance=self.global_variance)
        frame_cluster = self._fit_hierarchy(per_take, all_poses, segments)
        self.forest_ = forest if forest is not None else self.fit_forest(all_poses, frame_cluster)
        return self

    @one_blas_thread()
    def training_labels(
        self, takes: Sequence[Take], segments: Sequence[list[tuple[int, int]]] | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """The complete body poses of ``takes`` and each one's local-model label."""
        per_take = self._fit_body_space(takes)
        all_poses = np.concatenate([p for p, _ in per_take])
        return all_poses, self._fit_hierarchy(per_take, all_poses, segments)

    def _fit_hierarchy(self, per_take, all_poses: np.ndarray, segments) -> np.ndarray:
        segment_rows: list[np.ndarray] = []
        offset = 0
        for k, (poses, index) in enumerate(per_take):
            if segments is None:
                take_rows = self.segment(poses, index)
            else:
                take_rows = [np.arange(a, b) for a, b in segments[k]]
            segment_rows += [rows + offset for rows in take_rows]
            offset += len(poses)
        self.segment_lengths_ = np.asarray([len(r) for r in segment_rows], dtype=np.int64)
        features = np.stack([segment_feature(all_poses[rows]) for rows in segment_rows])
        segment_cluster = divisive_two_means(
            features, self.segment_lengths_, self.cluster_tolerance, self.min_cluster_frames, self.seed
        )
        frame_cluster = np.empty(len(all_poses), dtype=np.int64)
        for rows, cluster in zip(segment_rows, segment_cluster, strict=True):
            frame_cluster[rows] = cluster
        self.segment_cluster_ = segment_cluster
        self.local_models_ = [
            fit_pca(all_poses[frame_cluster == c], n_components=self.n_local_components)
            for c in range(int(segment_cluster.max()) + 1)
        ]
        return frame_cluster

    def fit_forest(self, poses: np.ndarray, labels: np.ndarray) -> ForestArrays:
        """The random forest from complete body poses to local-model labels."""
        forest = RandomForestClassifier(
            n_estimators=self.n_trees, min_samples_leaf=self.min_samples_leaf, random_state=self.seed, n_jobs=1
        ).fit(poses, labels)
        return ForestArrays.from_sklearn(forest)

    @property
    def n_segments_(self) -> int:
        return len(self.segment_lengths_)

    @property
    def n_local_models_(self) -> int:
        return len(self.local_models_)

    def to_arrays(self) -> dict[str, np.ndarray]:
        arrays = super().to_arrays()
        arrays |= {"segment_lengths": self.segment_lengths_, "segment_cluster": self.segment_cluster_}
        for i, local in enumerate(self.local_models_):
            arrays |= linear_model_arrays(local, f"local{i}_")
        return arrays | self.forest_.to_arrays("forest_")

    def model_summary(self) -> dict[str, int]:
        return super().model_summary() | {"segments": self.n_segments_, "local_models": self.n_local_models_}

    def check_hyper_parameters(self, n_markers: int) -> None:
        super().check_hyper_parameters(n_markers)
        params, owner = self.get_params(), self.method
        for key, low, high in (
            ("n_local_components", 1, 10_000),
            ("history", 0, 10_000),  # frames: 83 s at 120 Hz, far beyond the paper's 20
            ("segment_window", 2, 10**7),
            ("segment_step", 1, 10**7),
            ("min_cluster_frames", 1, 10**9),
            ("n_trees", 1, 10_000),
            ("min_samples_leaf", 1, 10**9),
            ("seed", 0, 2**32 - 1),  # scikit-learn's random_state range
        ):
            checks.in_range(owner, params, key, low, high, integer=True)
        checks.open_range(owner, params, "segment_variance", 0.0, 1.0)
        checks.open_range(owner, params, "segment_threshold", 0.0, 1e6)
        checks.open_range(owner, params, "cluster_tolerance", 0.0, 1e9)

    def _restore(self, arrays, marker_set: MarkerSet, training_files: Sequence[dict], n_training_frames: int) -> None:
        super()._restore(arrays, marker_set, training_files, n_training_frames)
        dim = self.body_space_.dimension
        self.segment_lengths_ = np.asarray(arrays["segment_lengths"])
        self.segment_cluster_ = np.asarray(arrays["segment_cluster"])
        n_local = check_hierarchy(self.segment_lengths_, self.segment_cluster_, n_training_frames)
        most = min(self.n_local_components, dim)
        self.local_models_ = [
            linear_model_from_arrays(arrays, f"local{i}_", f"local model {i}", dim, most) for i in range(n_local)
        ]
        self.forest_ = ForestArrays.from_arrays(arrays, "forest_", dim, checks.MAX_POSITION_MM)
        classes = self.forest_.classes
        if classes.min() < 0 or classes.max() >= n_local or len(self.forest_.roots) != self.n_trees:
            raise ValueError("forest does not match the local models or n_trees")

    def classify(self, complete_poses: np.ndarray) -> np.ndarray:
        return self.forest_.predict(complete_poses)

    @one_blas_thread()
    def fill(self, take: Take, timings: dict[str, float] | None = None) -> FillResult:
        """Fill ``take``; if ``timings`` is given, the seconds of each stage are stored in it
        (global, classification, local, total), as in the paper's Table 1."""
        check_is_fitted(self, ("global_model_", "local_models_", "forest_"))
        t0 = time.perf_counter()
        body, frames, enough = self._body_poses(take)
        groups = missing_patterns(np.isnan(body))
        global_filled, solvable = self.global_estimate(body, enough, groups)
        t1 = time.perf_counter()
        labels = np.full(take.n_frames, -1, dtype=np.int64)
        incomplete = solvable & np.isnan(body).any(axis=1)
        if incomplete.any():
            labels[incomplete] = self.classify(global_filled[incomplete])
        t2 = time.perf_counter()
        weights = mixture_weights(labels, len(self.local_models_), self.history)
        mixed = np.zeros_like(body)
        weight_sum = np.zeros(take.n_frames)
        for model_id, model in enumerate(self.local_models_):
            select = incomplete & (weights[:, model_id] > 0)
            if not select.any():
                continue
            estimate, unsolved = solve_missing(body, model, 3 * self.min_observed_markers, groups, select)
            ok = select & ~unsolved
            w = weights[ok, model_id]
            mixed[ok] += w[:, None] * estimate[ok]
            weight_sum[ok] += w
        local = incomplete & (weight_sum > 0)
        out = np.where(local[:, None], mixed / np.where(weight_sum > 0, weight_sum, 1.0)[:, None], global_filled)
        result = self._to_result(take, out, frames, solvable)
        if timings is not None:
            t3 = time.perf_counter()
            timings.update(global_estimate=t1 - t0, classification=t2 - t1, local_estimate=t3 - t2, total=t3 - t0)
        return result
