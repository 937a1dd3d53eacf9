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
    def from_arrays(cls, arrays, prefix: str) -> ForestArrays:
        forest = cls(**{name: np.asarray(arrays[f"{prefix}{name}"]) for name in cls.__dataclass_fields__})
        forest.validate()
        return forest

    def validate(self) -> None:
        n = len(self.left)
        if not (len(self.right) == len(self.feature) == len(self.threshold) == len(self.leaf_value) == n):
            raise ValueError("forest arrays have inconsistent lengths")
        inner = self.left >= 0
        for child in (self.left[inner], self.right[inner]):
            if child.size and (child.min() < 0 or child.max() >= n):
                raise ValueError("forest arrays point outside the node table")
        # Children always come after their parent, so evaluation cannot loop forever.
        if np.any(self.left[inner] <= np.flatnonzero(inner)) or np.any(self.right[inner] <= np.flatnonzero(inner)):
            raise ValueError("forest arrays are not a tree (a child precedes its parent)")
        if np.any(self.feature < 0):
            raise ValueError("forest arrays name a negative feature")
        if self.roots.size == 0 or self.roots.min() < 0 or self.roots.max() >= n:
            raise ValueError("forest roots point outside the node table")
        if self.leaf_value.shape[1] != len(self.classes):
            raise ValueError("forest leaf values do not match its classes")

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
