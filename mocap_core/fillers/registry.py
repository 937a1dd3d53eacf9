"""Method names -> filler classes, built from each filler's ``method`` attribute; the one
place that maps them, and the one place that applies fill-time settings.

Trained methods (subclasses of ``BodyPoseFiller``) come from a model directory; of their
hyper-parameters only those in ``FILL_TIME_PARAMS`` may change at fill time. Every other
filler takes all of its ``get_params`` at fill time (``adaptive`` all but its prior model).
"""

from __future__ import annotations

import copy
from collections.abc import Mapping

from sklearn.base import BaseEstimator

from mocap_core.adaptive import AdaptiveFiller
from mocap_core.fillers.body_space import BodyPoseFiller
from mocap_core.fillers.global_pca import GlobalPCAFiller
from mocap_core.fillers.interpolation import LinearInterpolationFiller, SplineInterpolationFiller
from mocap_core.fillers.kalman import KalmanSmootherFiller
from mocap_core.fillers.liu2006 import LiuMcMillanFiller
from mocap_core.fillers.parameters import coerce_params
from mocap_core.fillers.trial_pca import TrialPCAFiller

_FILLER_CLASSES: tuple[type[BaseEstimator], ...] = (
    AdaptiveFiller,
    LiuMcMillanFiller,
    GlobalPCAFiller,
    TrialPCAFiller,
    KalmanSmootherFiller,
    SplineInterpolationFiller,
    LinearInterpolationFiller,
)
FILLERS: dict[str, type[BaseEstimator]] = {cls.method: cls for cls in _FILLER_CLASSES}
METHODS: tuple[str, ...] = tuple(FILLERS)
# Trained fillers, and adaptive, which stands on a trained model as its prior.
MODEL_METHODS: tuple[str, ...] = tuple(name for name, cls in FILLERS.items() if issubclass(cls, BodyPoseFiller))
_NOT_SETTINGS = ("prior_model",)


def fill_time_defaults(method: str) -> dict[str, object]:
    """The settings ``method`` accepts at fill time, with their defaults."""
    cls = filler_class(method)
    params = cls().get_params(deep=False)
    allowed = getattr(cls, "FILL_TIME_PARAMS", None)
    return {k: v for k, v in params.items() if k not in _NOT_SETTINGS and (allowed is None or k in allowed)}


def check_settings(method: str, settings: Mapping[str, object] | None) -> dict[str, object]:
    """``settings`` typed and checked against ``method``'s fill-time parameters."""
    return coerce_params(method, fill_time_defaults(method), settings or {})


def filler_settings(filler: BaseEstimator) -> dict[str, object]:
    """The fill-time settings a filler runs with, for fill.json and MLflow."""
    return {k: v for k, v in filler.get_params(deep=False).items() if k in fill_time_defaults(filler.method)}


def build_filler(method: str, model: BodyPoseFiller | None = None, settings: Mapping | None = None) -> BaseEstimator:
    """A ready-to-fill filler: trained ones from ``model``, with ``settings`` applied."""
    cls = filler_class(method)
    typed = check_settings(method, settings)
    if method not in MODEL_METHODS:
        return cls(**typed).fit()
    if model is None:
        raise ValueError(f"method {method} needs a trained model (--model MODEL_DIR)")
    if method == AdaptiveFiller.method:
        return AdaptiveFiller(prior_model=model, **typed).fit()
    if method == GlobalPCAFiller.method:
        return model.as_global_pca().set_params(**typed)
    if model.method != method:
        raise ValueError(f"the model holds a {model.method} model, not {method}")
    return copy.copy(model).set_params(**typed)  # shares the fitted arrays


def filler_class(method: str) -> type[BaseEstimator]:
    if method not in FILLERS:
        raise ValueError(f"unknown method {method!r}; choose from {', '.join(METHODS)}")
    return FILLERS[method]
