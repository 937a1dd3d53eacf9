"""Constants chosen by measurement or by a target, in one place, each with what chose it.

LOSO: leave-one-subject-out over ../shared/data (benchmarks/ablation.py, learnt_placement.py).
"""

from __future__ import annotations

import numpy as np

# kernels.placement: the similarity weights exp(-d / 2T) of the training takes, d the distance
# between how a training take and this take wear the shown markers; chosen over LOSO of
# cmu41 and gait_pig (benchmarks/learnt_placement.py)
SIMILARITY_TEMPERATURE = 0.25

# adaptive.ensemble: the error model's bins of h, the sample's pinned distance from the gap
# borders, in seconds: widths doubling from 1/60 s (errors grow smoothly with h, on a log scale)
DISTANCE_BIN_EDGES_S = np.array([1 / 60, 1 / 30, 1 / 15, 2 / 15, 4 / 15, 8 / 15, 16 / 15, 32 / 15])

# adaptive.calibration, calibration="shares": the shares of normalised errors within one and two
# std that a Gaussian error gives, the tolerances (in percentage points) that weigh the two
# deviations, and the factors of the std tried; against "geometric", LOSO (cmu41, seed 0) summed
# deviation |1 std - 68| + |2 std - 95| over 11 scenarios fell from 99 to 64 points
SHARE_TARGETS = (0.68, 0.95)
SHARE_TOLERANCES = (5, 3)
SHARE_SCALES = np.linspace(0.8, 1.2, 41)
