"""mocap_core: the algorithms of mocap-fill, as a plain library (no orchestration)."""

from mocap_core.adaptive import AdaptiveFiller
from mocap_core.fillers.global_pca import GlobalPCAFiller
from mocap_core.fillers.interpolation import LinearInterpolationFiller, SplineInterpolationFiller
from mocap_core.fillers.kalman import KalmanSmootherFiller
from mocap_core.fillers.liu2006 import LiuMcMillanFiller
from mocap_core.fillers.trial_pca import TrialPCAFiller
from mocap_core.io.c3d import C3DError, read_take, write_filled_c3d
from mocap_core.markerset import CMU41, MarkerSet
from mocap_core.result import FillResult
from mocap_core.take import Take

__all__ = [
    "CMU41",
    "AdaptiveFiller",
    "C3DError",
    "FillResult",
    "GlobalPCAFiller",
    "KalmanSmootherFiller",
    "LinearInterpolationFiller",
    "LiuMcMillanFiller",
    "MarkerSet",
    "SplineInterpolationFiller",
    "Take",
    "TrialPCAFiller",
    "read_take",
    "write_filled_c3d",
]
