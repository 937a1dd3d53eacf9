"""Segment features and divisive 2-means clustering into a piecewise-linear hierarchy."""

from __future__ import annotations

import numpy as np
from sklearn.cluster import KMeans


def segment_feature(poses: np.ndarray) -> np.ndarray:
    """Mean pose followed by the symmetric square root of the covariance (both in mm).

    The square root keeps the covariance part in the same units as the mean and, unlike
    eigenvectors, has no sign ambiguity.
    """
    mean = poses.mean(axis=0)
    cov = np.cov(poses, rowvar=False) if len(poses) > 1 else np.zeros((poses.shape[1],) * 2)
    eigval, eigvec = np.linalg.eigh(cov)
    root = (eigvec * np.sqrt(np.maximum(eigval, 0.0))) @ eigvec.T
    return np.concatenate([mean, root[np.triu_indices_from(root)]])


def divisive_two_means(
    features: np.ndarray,
    sizes: np.ndarray,
    tolerance: float,
    min_cluster_frames: int,
    seed: int,
) -> np.ndarray:
    """Split clusters with 2-means until each one's radius (largest member distance to its
    centroid) is within ``tolerance``. A split that would leave a child with fewer than
    ``min_cluster_frames`` frames is not made. Returns a cluster id per feature row."""
    labels = np.zeros(len(features), dtype=np.int64)
    pending = [np.arange(len(features))]
    done: list[np.ndarray] = []
    while pending:
        members = pending.pop()
        points = features[members]
        radius = np.linalg.norm(points - points.mean(axis=0), axis=1).max() if len(members) else 0.0
        if len(members) < 2 or radius <= tolerance:
            done.append(members)
            continue
        split = KMeans(n_clusters=2, n_init=10, random_state=seed).fit_predict(points)
        children = [members[split == 0], members[split == 1]]
        if min(sizes[c].sum() for c in children) < min_cluster_frames or min(len(c) for c in children) == 0:
            done.append(members)
            continue
        pending.extend(children)
    done.sort(key=lambda m: int(m.min()))
    for cluster, members in enumerate(done):
        labels[members] = cluster
    return labels


def check_hierarchy(segment_lengths: np.ndarray, segment_cluster: np.ndarray, n_frames: int) -> int:
    """Raise ``ValueError`` unless these are what ``divisive_two_means`` and the segmentation
    give for ``n_frames`` complete frames: one positive length and one cluster id per segment,
    lengths summing to the frames, and every id from 0 to the largest used. Returns the number
    of clusters."""
    lengths, clusters = np.asarray(segment_lengths), np.asarray(segment_cluster)
    if lengths.dtype.kind not in "iu" or clusters.dtype.kind not in "iu":
        raise ValueError("segment lengths and clusters are not stored as integers")
    if lengths.ndim != 1 or clusters.shape != lengths.shape or lengths.size == 0:
        raise ValueError(f"segment lengths {lengths.shape} and clusters {clusters.shape} are not one per segment")
    if lengths.min() < 1 or int(lengths.sum()) != n_frames:
        raise ValueError(f"segment lengths are not positive or do not sum to the {n_frames} training frames")
    if clusters.min() < 0 or np.unique(clusters).size != int(clusters.max()) + 1:
        raise ValueError("segment clusters do not number the clusters from 0 without a gap")
    return int(clusters.max()) + 1
