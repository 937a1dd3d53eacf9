"""The gap scenarios of ``evaluate``.

Scenarios (masks of samples to remove; only samples observed in the original are removed,
so samples missing in the original are never scored):
- ``protocol``: the paper's: for each N, N random markers missing per 1-second window.
- ``S1``: 8 markers missing with the set changing every second, the first and last second
  complete (gaps only in the middle); ``S2``: the same, but the gaps also cover the start
  and the end of the take.
- ``long``: 1, 3 or 5 markers missing continuously for 2, 5 or 10 seconds.
- ``single``: 5 markers each missing for one 2-second gap somewhere inside the take, the rest
  complete (complete frames remain, as in Gløersen & Federolf's evaluation).
- ``short``: 5 markers missing in gaps of exactly 3, 6 or 11 frames (under 0.1 s at 120 Hz).
- ``noisy``: the protocol at N=5 with clean borders, and with the 3 observed samples on each side
  of every gap drifting by a ramp up to 10 or 40 mm (one random direction per gap); scored against
  the clean truth.
- ``jump``: the protocol at N=5 on the take with its second half moved by 1 m (input and truth).
- ``sparse``: takes of at least 20 s only; 5 markers each missing for one 2-second gap, 3 draws.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from mocap_core.evaluation.protocol import jumped, noisy_borders, single_gaps, window_gaps
from mocap_core.take import Take

LONG_GAPS = ((1, 2.0), (3, 5.0), (5, 10.0))
SHORT_GAP_FRAMES = (3, 6, 11)  # below 0.1 s at 120 Hz
SPLINE_SCENARIO_MISSING = 8
SINGLE_GAP = (5, 2.0)  # markers, seconds
BORDER_DRIFT_MM = (10.0, 40.0)
JUMP_MM = 1000.0
SPARSE = (5, 2.0, 20.0, 3)  # markers, gap seconds, shortest take in seconds, draws per seed
SUBSETS = ("seen", "never_seen")


@dataclass(frozen=True)
class Scenario:
    group: str  # protocol, S1, S2, long
    label: str  # the row name in tables
    n_missing: int
    window_s: float
    clear_ends: bool = False
    window_frames: int = 0  # a fixed gap length in frames, with an equal observed stretch between gaps
    single_gap: bool = False  # one gap of window_s per chosen marker, not one per window
    border_mm: float = 0.0  # the largest drift of the observed samples next to each gap
    jump_mm: float = 0.0  # the take's second half moved by this much
    min_take_s: float = 0.0  # shorter takes are left out
    draws: int = 1  # independent gap draws per seed

    def cases(self, take: Take, seed: int) -> list[tuple[Take, np.ndarray, Take]]:
        """(truth, removed samples, gapped input) for each draw; none for a take too short."""
        if take.n_frames < self.min_take_s * take.frame_rate:
            return []
        if self.jump_mm:
            take = take.with_positions(jumped(take.positions, self.jump_mm, seed))
        out = []
        for draw in range(self.draws):
            draw_seed = seed if self.draws == 1 else seed * 1000 + draw
            mask = self.mask(take, draw_seed)
            gapped = take.with_missing(mask)
            if self.border_mm:
                gapped = gapped.with_positions(noisy_borders(gapped.positions, mask, self.border_mm, draw_seed))
            out.append((take, mask, gapped))
        return out

    def mask(self, take: Take, seed: int) -> np.ndarray:
        if self.single_gap:
            n_missing = min(self.n_missing, take.n_markers)
            gap = max(1, round(self.window_s * take.frame_rate))
            return single_gaps(take.n_frames, take.n_markers, n_missing, gap, seed) & take.observed
        window = self.window_frames or max(1, round(self.window_s * take.frame_rate))
        n_missing = min(self.n_missing, take.n_markers)
        mask = window_gaps(take.n_frames, take.n_markers, n_missing, window, seed)
        if self.window_frames:
            # every other window complete, so each gap lasts exactly window_frames
            mask[(np.arange(take.n_frames) // window) % 2 == 1] = False
        if self.clear_ends:
            edge = max(1, round(take.frame_rate))
            mask[:edge] = False
            mask[-edge:] = False
        return mask & take.observed


def scenarios(missing: Iterable[int] = (5, 8, 10, 15, 20)) -> list[Scenario]:
    out = [Scenario("protocol", f"N={n}", n, 1.0) for n in missing]
    out.append(Scenario("S1", "S1", SPLINE_SCENARIO_MISSING, 1.0, clear_ends=True))
    out.append(Scenario("S2", "S2", SPLINE_SCENARIO_MISSING, 1.0))
    out += [Scenario("long", f"{n} x {s:g} s", n, s) for n, s in LONG_GAPS]
    n, s = SINGLE_GAP
    out.append(Scenario("single", f"{n} x one {s:g} s gap", n, s, single_gap=True))
    out += [Scenario("short", f"5 x {f} frames", 5, 0.0, clear_ends=True, window_frames=f) for f in SHORT_GAP_FRAMES]
    out.append(Scenario("noisy", "N=5 clean borders", 5, 1.0))
    out += [Scenario("noisy", f"N=5 borders {mm:g} mm", 5, 1.0, border_mm=mm) for mm in BORDER_DRIFT_MM]
    out.append(Scenario("jump", f"N=5 {JUMP_MM / 1000:g} m jump", 5, 1.0, jump_mm=JUMP_MM))
    n, s, shortest, draws = SPARSE
    label = f"{n} x one {s:g} s gap in takes of {shortest:g} s or more"  # MLflow-safe: no comma
    out.append(Scenario("sparse", label, n, s, single_gap=True, min_take_s=shortest, draws=draws))
    return out


SCENARIO_GROUPS = ("protocol", "S1", "S2", "long", "single", "short", "noisy", "jump", "sparse")


def select_scenarios(plan: list[Scenario], groups: Iterable[str] | None) -> list[Scenario]:
    """The scenarios of ``groups`` (all when None), refusing a name that is not a group."""
    if groups is None:
        return plan
    groups = list(groups)
    unknown = [g for g in groups if g not in SCENARIO_GROUPS]
    if unknown or not groups:
        raise ValueError(
            f"unknown scenario group(s) {', '.join(unknown) or '(none)'}: use {', '.join(SCENARIO_GROUPS)}"
        )
    return [s for s in plan if s.group in groups]
