"""Method names on the command line -> filler objects, the one place that maps them."""

from __future__ import annotations

from mocap_core.fillers.adaptive import AdaptiveFiller
from mocap_core.fillers.interpolation import LinearInterpolationFiller, SplineInterpolationFiller
from mocap_core.fillers.trial_pca import TrialPCAFiller
from mocap_core.io.model_store import load_model, read_metadata
from mocap_core.markerset import MarkerSet

METHODS = ("adaptive", "liu2006", "global-pca", "trial-pca", "spline", "linear")
MODEL_METHODS = ("adaptive", "liu2006", "global-pca")


def build_methods(
    names: list[str], model_dir: str | None, adaptive_params: dict | None = None
) -> tuple[dict, MarkerSet | None]:
    """Fillers by name, and the model's marker set when a model is given."""
    unknown = [n for n in names if n not in METHODS]
    if unknown:
        raise ValueError(f"unknown method(s) {', '.join(unknown)}; choose from {', '.join(METHODS)}")
    needing = [n for n in names if n in MODEL_METHODS]
    if needing and not model_dir:
        raise ValueError(f"method(s) {', '.join(needing)} need --model MODEL_DIR")
    model = load_model(model_dir) if needing else None
    marker_set = MarkerSet.from_dict(read_metadata(model_dir)["marker_set"]) if model_dir else None
    if "liu2006" in names and model.method != "liu2006":
        raise ValueError(f"{model_dir}: holds a {model.method} model, not liu2006")
    factories = {
        "adaptive": lambda: AdaptiveFiller(prior_model=model, **(adaptive_params or {})),
        "liu2006": lambda: model,
        "global-pca": lambda: model.as_global_pca(),
        "trial-pca": TrialPCAFiller,
        "spline": SplineInterpolationFiller,
        "linear": LinearInterpolationFiller,
    }
    return {name: factories[name]() for name in names}, marker_set
