"""The subject-adaptive filler: its members, their self-validated combination and calibration
(``docs/method.md``). Shared numerics stay in ``mocap_core.kernels``."""

from mocap_core.adaptive.filler import AdaptiveFiller

__all__ = ["AdaptiveFiller"]
