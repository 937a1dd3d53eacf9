"""Fillers by name from a model directory: the one place where the registry meets the model
store (above both, so neither imports the other)."""

from __future__ import annotations

from collections.abc import Mapping

from sklearn.base import BaseEstimator

from mocap_core.fillers.registry import MODEL_METHODS, build_filler, filler_class
from mocap_core.io.model_store import load_model, read_metadata
from mocap_core.markerset import MarkerSet


def build_methods(
    names: list[str], model_dir: str | None, settings: Mapping[str, Mapping] | None = None
) -> tuple[dict[str, BaseEstimator], MarkerSet | None]:
    """Fillers by name (settings per method name), and the model's marker set when a model is given."""
    for name in names:
        filler_class(name)
    needing = [n for n in names if n in MODEL_METHODS]
    if needing and not model_dir:
        raise ValueError(f"method(s) {', '.join(needing)} need --model MODEL_DIR")
    model = load_model(model_dir) if needing else None
    marker_set = MarkerSet.from_dict(read_metadata(model_dir)["marker_set"]) if model_dir else None
    settings = settings or {}
    return {name: build_filler(name, model, settings.get(name)) for name in names}, marker_set
