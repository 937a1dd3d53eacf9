"""A random forest held as plain arrays: trained by scikit-learn, stored and evaluated
without pickle, so loading a model file can never execute code."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from sklearn.ensemble import RandomForestClassifier


@dataclass(frozen=True)
class ForestArrays:
    left: np.ndarray  # (nodes,) int64, -1 at leaves
    right: np.ndarray
    feature: np.ndarray
    threshold: np.ndarray  # float64
    leaf_value: np.ndarray  # (nodes, classes) class fractions
    roots: np.ndarray  # (trees,) index of each tree's first node
    classes: np.ndarray  # (classes,) int64

    @classmethod
    def from_sklearn(cls, forest: RandomForestClassifier) -> ForestArrays:
        parts = {k: [] for k in ("left", "right", "feature", "threshold", "value")}
        roots = []
        offset = 0
        for estimator in forest.estimators_:
            tree = estimator.tree_
            roots.append(offset)
            leaf = tree.children_left == -1
            parts["left"].append(np.where(leaf, -1, tree.children_left + offset))
            parts["right"].append(np.where(leaf, -1, tree.children_right + offset))
            parts["feature"].append(np.where(leaf, 0, tree.feature))
            parts["threshold"].append(tree.threshold)
            value = tree.value[:, 0, :]
            parts["value"].append(value / np.maximum(value.sum(axis=1, keepdims=True), 1e-300))
            offset += tree.node_count
        return cls(
            left=np.concatenate(parts["left"]).astype(np.int64),
            right=np.concatenate(parts["right"]).astype(np.int64),
            feature=np.concatenate(parts["feature"]).astype(np.int64),
            threshold=np.concatenate(parts["threshold"]).astype(np.float64),
            leaf_value=np.concatenate(parts["value"]).astype(np.float64),
            roots=np.asarray(roots, dtype=np.int64),
            classes=np.asarray(forest.classes_, dtype=np.int64),
        )

    def to_arrays(self, prefix: str) -> dict[str, np.ndarray]:
        return {f"{prefix}{name}": getattr(self, name) for name in self.__dataclass_fields__}

    @classmethod
    def from_arrays(cls, arrays, prefix: str, n_features: int, threshold_limit: float) -> ForestArrays:
        """The forest saved by ``to_arrays``, checked by ``validate``."""
        forest = cls(**{name: np.asarray(arrays[f"{prefix}{name}"]) for name in cls.__dataclass_fields__})
        forest.validate(n_features, threshold_limit)
        return forest

    def validate(self, n_features: int, threshold_limit: float) -> None:
        """Raise ``ValueError`` unless these arrays are trees that evaluation walks from each root
        to a leaf: consistent shapes, children inside their own tree and after their parent,
        features below ``n_features``, finite thresholds within +-``threshold_limit`` and leaf
        values that are class fractions."""
        integers = (self.left, self.right, self.feature, self.roots, self.classes)
        floats = (self.threshold, self.leaf_value)
        if any(a.dtype.kind not in "iu" for a in integers) or any(a.dtype.kind != "f" for a in floats):
            raise ValueError("forest arrays are not stored as integers and floats")
        n = len(self.left)
        if any(a.ndim != 1 for a in (*integers, self.threshold)) or self.leaf_value.ndim != 2:
            raise ValueError("forest arrays have the wrong number of dimensions")
        if not (len(self.right) == len(self.feature) == len(self.threshold) == len(self.leaf_value) == n):
            raise ValueError("forest arrays have inconsistent lengths")
        if self.roots.size == 0 or self.roots[0] != 0 or np.any(np.diff(self.roots) <= 0) or self.roots[-1] >= n:
            raise ValueError("forest roots do not start each tree in order inside the node table")
        inner = self.left >= 0
        if np.any(inner != (self.right >= 0)) or np.any(self.left[~inner] != -1) or np.any(self.right[~inner] != -1):
            raise ValueError("forest arrays have a node with one child, or an invalid leaf marker")
        for child in (self.left[inner], self.right[inner]):
            if child.size and child.max() >= n:
                raise ValueError("forest arrays point outside the node table")
        parents = np.flatnonzero(inner)
        tree = np.searchsorted(self.roots, np.arange(n), side="right") - 1
        for child in (self.left[inner], self.right[inner]):
            # Children always come after their parent, so evaluation cannot loop forever.
            if np.any(child <= parents):
                raise ValueError("forest arrays are not a tree (a child precedes its parent)")
            if np.any(tree[child] != tree[parents]):
                raise ValueError("forest arrays link a node to another tree")
        if np.any(self.feature < 0) or np.any(self.feature >= n_features):
            raise ValueError(f"forest arrays name features outside [0, {n_features})")
        if not np.isfinite(self.threshold).all() or np.abs(self.threshold).max() > threshold_limit:
            raise ValueError(f"forest thresholds are not finite within {threshold_limit:g}")
        classes = len(self.classes)
        if classes == 0 or self.leaf_value.shape[1] != classes or np.any(np.diff(self.classes) <= 0):
            raise ValueError("forest leaf values do not match its classes, or its classes repeat")
        values = self.leaf_value
        if not np.isfinite(values).all() or values.min() < 0 or np.abs(values.sum(axis=1) - 1).max() > 1e-9:
            raise ValueError("forest leaf values are not class fractions (finite, from 0 to 1, summing to 1)")

    def predict_proba(self, x: np.ndarray) -> np.ndarray:
        """Mean class fractions over trees; X is compared in float32 as scikit-learn does."""
        x32 = np.asarray(x, dtype=np.float32)
        n_rows, n_trees = len(x32), len(self.roots)
        nodes = np.tile(self.roots, n_rows)  # (rows * trees,), row-major
        active = np.arange(n_rows * n_trees)
        while active.size:
            current = nodes[active]
            inner = self.left[current] >= 0
            active, current = active[inner], current[inner]
            go_left = x32[active // n_trees, self.feature[current]] <= self.threshold[current]
            nodes[active] = np.where(go_left, self.left[current], self.right[current])
        return self.leaf_value[nodes].reshape(n_rows, n_trees, -1).mean(axis=1)

    def predict(self, x: np.ndarray) -> np.ndarray:
        return self.classes[np.argmax(self.predict_proba(x), axis=1)]
