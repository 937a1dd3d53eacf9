"""One capture take in memory: marker positions, what was observed, and where it came from."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from mocap_core.markerset import MarkerSet

# A take whose file has fewer of the marker set's markers than this is not filled by a
# model of that set (the CLI refuses it; the bulk flow falls back to trial-pca).
MIN_SEEN_MARKER_SHARE = 0.5


@dataclass(frozen=True)
class Take:
    """Positions are (frames, markers, 3) float64 in mm; missing samples are NaN.

    ``observed`` is (frames, markers) and always equals ``~isnan(positions).any(-1)``.
    """

    positions: np.ndarray
    marker_set: MarkerSet
    frame_rate: float
    source_path: str = ""
    sha256: str = ""
    ignored_points: tuple[str, ...] = field(default=())
    first_frame: int = 0  # the file's first frame, 0-based (C3D numbers it first_frame + 1)
    absent_markers: tuple[str, ...] = field(default=())  # of the set, not in the file at all

    def __post_init__(self) -> None:
        pos = np.asarray(self.positions, dtype=np.float64)
        if pos.ndim != 3 or pos.shape[2] != 3:
            raise ValueError(f"positions must be (frames, markers, 3), got {pos.shape}")
        if pos.shape[1] != len(self.marker_set):
            raise ValueError(
                f"positions have {pos.shape[1]} markers, marker set {self.marker_set.name!r} has {len(self.marker_set)}"
            )
        # A sample is all-or-nothing: one NaN coordinate makes the marker missing.
        pos = pos.copy()
        pos[np.isnan(pos).any(axis=2)] = np.nan
        object.__setattr__(self, "positions", pos)

    @property
    def observed(self) -> np.ndarray:
        return ~np.isnan(self.positions[:, :, 0])

    @property
    def n_frames(self) -> int:
        return self.positions.shape[0]

    @property
    def n_markers(self) -> int:
        return self.positions.shape[1]

    @property
    def labels(self) -> tuple[str, ...]:
        return self.marker_set.labels

    @property
    def name(self) -> str:
        return self.source_path.rsplit("/", 1)[-1] if self.source_path else "<memory>"

    @property
    def frame_numbers(self) -> np.ndarray:
        """The C3D's own frame numbers (1-based, from the file's first frame): the one frame
        base of every output (C3D, TRC, Parquet, fill.json)."""
        return self.first_frame + 1 + np.arange(self.n_frames, dtype=np.int64)

    @property
    def times_s(self) -> np.ndarray:
        """Time of each frame in seconds since the capture's frame 1."""
        return (self.frame_numbers - 1) / self.frame_rate

    def with_positions(self, positions: np.ndarray) -> Take:
        return replace(self, positions=positions)

    def every_kth_frame(self, k: int) -> Take:
        """Every ``k``-th frame, at ``frame_rate / k`` (frame numbers are not kept)."""
        return replace(self, positions=self.positions[::k], frame_rate=self.frame_rate / k)

    def with_missing(self, remove: np.ndarray) -> Take:
        """A copy with the samples where ``remove`` (frames, markers) is True set missing."""
        pos = self.positions.copy()
        pos[np.asarray(remove, dtype=bool)] = np.nan
        return replace(self, positions=pos)

    def in_order(self, labels: list[str]) -> Take:
        """The markers named in ``labels`` (those the take has), in that order."""
        keep = [label for label in labels if label in self.marker_set.labels]
        columns = [self.marker_set.index(label) for label in keep]
        marker_set = MarkerSet(self.marker_set.name, tuple(keep))
        absent = tuple(label for label in self.absent_markers if label in keep)
        return replace(self, positions=self.positions[:, columns], marker_set=marker_set, absent_markers=absent)

    @property
    def seen_marker_share(self) -> float:
        """Share of the marker set observed in at least one frame."""
        return float(self.observed.any(axis=0).mean())


def model_mismatch(take: Take, file_labels: list[str]) -> str | None:
    """Why a model of ``take.marker_set`` should not fill this take, or None. The one rule of
    the CLI (which refuses) and the bulk flow (which falls back): the file's physical markers
    must fit the set (``fits_set``: they match it, or hold nearly all of its markers, the other
    points being kept untouched and listed as ignored) and at least half of the set's markers
    must be seen somewhere in the take."""
    from mocap_core.markerset import NEARLY_ALL_MARKERS, fits_set, set_coverage, set_match

    if not fits_set(file_labels, take.marker_set):
        unknown = len(set(file_labels) - set(take.labels))
        return (
            f"its markers are another set than the model's {take.marker_set.name!r} "
            f"({set_match(file_labels, take.marker_set):.0%} shared, "
            f"{set_coverage(file_labels, take.marker_set):.0%} of the model's markers, "
            f"{NEARLY_ALL_MARKERS:.0%} needed; {len(take.absent_markers)} of the model's markers absent, "
            f"{unknown} the model does not know)"
        )
    if take.seen_marker_share < MIN_SEEN_MARKER_SHARE:
        unseen = [label for label, seen in zip(take.labels, take.observed.any(axis=0), strict=True) if not seen]
        return (
            f"lacks {len(unseen)} of the model's {take.n_markers} markers "
            f"({', '.join(unseen[:8])}{', ...' if len(unseen) > 8 else ''})"
        )
    return None
