"""A take's gaps as one picture: markers (rows) against time (frames below, seconds above),
with the observed samples, the filled ones coloured by their estimated standard deviation (on
one scale for every take), the ones left missing coloured by the reason, and the markers the
take never shows marked in their row's label.

The picture is one image drawn with ``imshow``: time is cut into at most ``MAX_COLUMNS`` bins
and each bin shows the most telling state of its samples (left missing, then filled, then
missing, then observed), so a one-frame gap in a 100,000-frame take stays visible and the
drawing time does not grow with the take's length.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mocap_core.fill_report import LEFT_MISSING_REASONS, UNCERTAIN_STD_MM
from mocap_core.result import FillResult
from mocap_core.take import Take

MAX_COLUMNS = 1600
STD_SCALE_MM = (0.0, UNCERTAIN_STD_MM)  # the colour scale of filled samples, the same for every take
STD_COLOURMAP = "viridis"

# Body parts of the built-in marker sets' labels (cmu41 and pig59), in the order drawn.
BODY_PARTS: dict[str, tuple[str, ...]] = {
    "head": ("LFHD", "RFHD", "LBHD", "RBHD"),
    "trunk": ("C7", "T2", "T6", "T10", "T12", "RBAK", "RBAC", "CLAV", "STRN"),
    "left arm": ("LSHO", "LUPA", "LELB", "LFRM", "LWRA", "LWRB", "LFIN"),
    "right arm": ("RSHO", "RUPA", "RELB", "RFRM", "RWRA", "RWRB", "RFIN"),
    "pelvis": ("LFWT", "RFWT", "LBWT", "RBWT", "SACR", "LASI", "RASI", "LPSI", "RPSI"),
    "left leg": ("LTHI", "LKNE", "LHFB", "LTUB", "LTIB", "LSHN", "LANK"),
    "left foot": tuple(f"L{m}" for m in "HEE TOE MT5 CPG LCA STL NAV P1M P5M D5M HLX".split()),
    "right leg": ("RTHI", "RKNE", "RHFB", "RTUB", "RTIB", "RSHN", "RANK"),
    "right foot": tuple(f"R{m}" for m in "HEE TOE MT5 CPG LCA STL NAV P1M P5M D5M HLX".split()),
}
_PART_OF = {label: part for part, labels in BODY_PARTS.items() for label in labels}
OTHER_PART = "other points"

# Sample states, in increasing order of what a bin shows when its samples differ.
OBSERVED, MISSING, FILLED = 0, 1, 2
_REASON_KEYS = tuple(LEFT_MISSING_REASONS)
_LEFT = {key: 3 + i for i, key in enumerate(_REASON_KEYS)}  # left missing, by reason
_COLOURS = {
    OBSERVED: "#d4d4d4",
    MISSING: "#e31a1c",
    _LEFT["absent"]: "#3a3a3a",
    _LEFT["never_seen"]: "#000000",
    _LEFT["few_markers"]: "#e31a1c",
    _LEFT["uncertain"]: "#ff7f00",
    _LEFT["no_estimate"]: "#b15928",
}
_FILLED_WITHOUT_STD = "#f781bf"
_LABELS = {
    OBSERVED: "observed",
    MISSING: "missing",
    _LEFT["absent"]: "left: marker absent from the file",
    _LEFT["never_seen"]: "left: never observed, no estimate",
    _LEFT["few_markers"]: "left: fewer than 4 markers seen",
    _LEFT["uncertain"]: "left: std above the limit / no body frame",
    _LEFT["no_estimate"]: "left: method gave no estimate",
}


def row_order(labels: tuple[str, ...] | list[str], file_labels: list[str] | None = None) -> list[tuple[str, list[int]]]:
    """Rows as (body part, column indices of ``labels``): in the file's order within each part,
    the parts in BODY_PARTS' order and labels of no known part last. Without any known label the
    markers keep the file's order in one group."""
    position = {label: i for i, label in enumerate(file_labels or [])}
    in_file_order = sorted(range(len(labels)), key=lambda c: (position.get(labels[c], len(position)), c))
    if not any(label in _PART_OF for label in labels):
        return [("", in_file_order)]
    groups: dict[str, list[int]] = {part: [] for part in (*BODY_PARTS, OTHER_PART)}
    for column in in_file_order:
        groups[_PART_OF.get(labels[column], OTHER_PART)].append(column)
    return [(part, columns) for part, columns in groups.items() if columns]


def sample_states(take: Take, result: FillResult | None = None, report: dict | None = None) -> np.ndarray:
    """(frames, markers) int8: OBSERVED, MISSING (before a fill), FILLED, or left missing by
    the reason ``report``'s gap list gives (``fill_report.gap_report``)."""
    observed = take.observed
    states = np.where(observed, OBSERVED, MISSING).astype(np.int8)
    if result is None:
        return states
    states[result.filled] = FILLED
    by_text = {text: _LEFT[key] for key, text in LEFT_MISSING_REASONS.items()}
    column_of = {label: c for c, label in enumerate(take.labels)}
    base = (report or {}).get("first_frame", take.first_frame + 1)
    left = result.unfilled
    for gap in (report or {}).get("gap_list", ()):
        if gap.get("left_missing"):
            c, a, b = column_of[gap["marker"]], gap["start_frame"] - base, gap["stop_frame"] - base
            states[a:b, c] = np.where(
                left[a:b, c], by_text.get(gap.get("reason"), _LEFT["no_estimate"]), states[a:b, c]
            )
    states[left & (states == MISSING)] = _LEFT["no_estimate"]  # a report without reasons
    return states


def _binned(
    states: np.ndarray, std: np.ndarray | None, n_columns: int
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """Each bin's most telling state and the largest std of its filled samples (NaN if none)."""
    n = states.shape[0]
    starts = np.unique(np.linspace(0, n, n_columns, endpoint=False).astype(np.int64))
    binned = np.maximum.reduceat(states, starts, axis=0)
    binned_std = None
    if std is not None:
        shown = np.where(states == FILLED, np.nan_to_num(std, nan=-1.0, posinf=np.inf), -np.inf)
        binned_std = np.maximum.reduceat(shown, starts, axis=0)
        binned_std[binned_std < 0] = np.nan  # no filled sample in the bin, or none with a std
    return binned, binned_std, starts


def draw_gap_picture(
    take: Take,
    target: str | Path,
    result: FillResult | None = None,
    report: dict | None = None,
    file_labels: list[str] | None = None,
) -> Path:
    """Draw the take's gaps (before a fill without ``result``; after it with the result and its
    ``gap_report``) into a PNG at ``target``."""
    import matplotlib  # drawn on a bare Figure: the Agg renderer, whatever pyplot's backend
    from matplotlib.colors import Normalize, to_rgba
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch

    target = Path(target)
    if take.n_frames == 0 or take.n_markers == 0:
        raise ValueError(f"{take.name}: no frames or no markers to draw")
    states = sample_states(take, result, report)
    std = result.std_mm if result is not None else None
    binned, binned_std, starts = _binned(states, std, min(MAX_COLUMNS, max(take.n_frames, 1)))
    groups = row_order(take.labels, file_labels)
    columns = [c for _, cs in groups for c in cs]
    never_seen = ~take.observed.any(axis=0)

    rgba = np.zeros((len(columns), binned.shape[0], 4))
    lookup = np.array([to_rgba(_COLOURS.get(k, "#ffffff")) for k in range(3 + len(_REASON_KEYS))])
    codes = binned[:, columns].T
    rgba[:] = lookup[codes]
    filled = codes == FILLED
    no_std = filled
    norm = Normalize(*STD_SCALE_MM, clip=True)
    cmap = matplotlib.colormaps[STD_COLOURMAP]
    if binned_std is not None:
        values = binned_std[:, columns].T
        no_std = filled & ~np.isfinite(values)
        rgba[filled & ~no_std] = cmap(norm(values[filled & ~no_std]))
    rgba[no_std] = to_rgba(_FILLED_WITHOUT_STD)

    n_rows = len(columns)
    font = 7 if n_rows <= 80 else max(3, 7 * 80 / n_rows)
    height = min(2.6 + 0.14 * n_rows * font / 7, 40)
    fig = Figure(figsize=(13, height), dpi=100)
    ax = fig.add_axes((0.11, 1.6 / height, 0.78, 1 - 2.6 / height))
    base = take.first_frame + 1
    last = base + take.n_frames
    edges = np.append(starts, take.n_frames) + base - 0.5
    ax.imshow(rgba, aspect="auto", interpolation="nearest", extent=(edges[0], edges[-1], n_rows, 0))
    absent = set(take.absent_markers)
    names = [_row_name(take.labels[c], take.labels[c] in absent, never_seen[c]) for c in columns]
    ax.set_yticks([])
    for row, name in enumerate(names):  # plain texts: a tick each would cost several artists
        ax.text(-0.004, 1 - (row + 0.5) / n_rows, name, transform=ax.transAxes, ha="right", va="center", fontsize=font)
    ax.set_xlabel("frame")
    rate = take.frame_rate
    top = ax.secondary_xaxis("top", functions=(lambda f: (f - base) / rate, lambda s: s * rate + base))
    top.set_xlabel("time (s)")
    row = 0
    for part, cs in groups:
        if part:
            ax.text(
                1.005, 1 - (row + len(cs) / 2) / n_rows, part, transform=ax.transAxes, va="center", fontsize=font + 1
            )
        row += len(cs)
        if row < n_rows:
            ax.axhline(row, color="white", linewidth=1.5)
    ax.set_xlim(base - 0.5, last - 0.5)
    fig.suptitle(_title(take, result, report, never_seen), y=1 - 0.1 / height, va="top", fontsize=9)

    shown = set(np.unique(codes).tolist())
    handles = [Patch(color=_COLOURS[k], label=_LABELS[k]) for k in sorted(shown - {FILLED}) if k in _LABELS]
    if no_std.any():
        handles.append(Patch(color=_FILLED_WITHOUT_STD, label="filled (no std)"))
    if handles:
        fig.legend(handles=handles, loc="lower left", ncol=min(len(handles), 4), fontsize=7, frameon=False)
    if result is not None and std is not None:
        bar_ax = fig.add_axes((0.62, 0.25 / height, 0.27, 0.12 / height))
        bar = fig.colorbar(matplotlib.cm.ScalarMappable(norm=norm, cmap=cmap), cax=bar_ax, orientation="horizontal")
        bar.set_label(f"filled: estimated std (mm; {STD_SCALE_MM[1]:g} and above at the right end)", fontsize=7)
        bar.ax.xaxis.set_label_position("top")
        bar.ax.tick_params(labelsize=7)
    target.parent.mkdir(parents=True, exist_ok=True)
    with open(target, "wb") as handle:
        fig.savefig(handle, format="png")
    return target


def _row_name(label: str, absent: bool, never_seen: bool) -> str:
    if absent:
        return f"{label} (not in the file)"
    return f"{label} (never seen)" if never_seen else label


def _title(take: Take, result: FillResult | None, report: dict | None, never_seen: np.ndarray) -> str:
    seconds = take.n_frames / take.frame_rate if take.frame_rate else 0.0
    missing = int((~take.observed).sum())
    starts = np.diff(np.vstack([np.ones((1, take.n_markers), bool), take.observed]).astype(np.int8), axis=0) == -1
    n_gaps = int(np.count_nonzero(starts))
    head = (
        f"{take.name}: {take.n_frames:,} frames ({seconds:.1f} s at {take.frame_rate:g} Hz), {take.n_markers} markers"
        f" ({int(never_seen.sum())} never seen), {n_gaps:,} gaps, {missing:,} samples missing"
    )
    if take.ignored_points:
        head += f"; {len(take.ignored_points)} other points of the file not drawn"
    if result is None:
        return head
    line = f"filled {result.n_filled:,} ({result.method}), left missing {result.n_unfilled:,}"
    largest = (report or {}).get("std_mm_max")
    if largest is not None:
        line += f", largest std {largest:.1f} mm"
    return head + "\n" + line
