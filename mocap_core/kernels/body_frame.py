"""The body frame: origin at C7, z = world up, x = horizontal LSHO->RSHO, y = z x x.

Because z stays world-up, each frame is a translation plus a heading (yaw) angle, so the
transform is exactly invertible and a rigid fit of visible torso markers is a 2-D problem.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mocap_core.markerset import LEFT_SHOULDER, ORIGIN_MARKER, RIGHT_SHOULDER, MarkerSet

_MIN_SHOULDER_SPAN_MM = 1.0


@dataclass(frozen=True)
class BodyFrames:
    """Per-frame origin (frames, 3) and heading (frames,); NaN where no frame could be found."""

    origin: np.ndarray
    heading: np.ndarray

    @property
    def known(self) -> np.ndarray:
        return ~np.isnan(self.heading)


def _rotation(heading: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return np.cos(heading), np.sin(heading)


def to_body(positions: np.ndarray, frames: BodyFrames) -> np.ndarray:
    """World (frames, markers, 3) -> body coordinates."""
    c, s = _rotation(frames.heading)
    d = positions - frames.origin[:, None, :]
    out = np.empty_like(d)
    out[..., 0] = c[:, None] * d[..., 0] + s[:, None] * d[..., 1]
    out[..., 1] = -s[:, None] * d[..., 0] + c[:, None] * d[..., 1]
    out[..., 2] = d[..., 2]
    return out


def to_world(body: np.ndarray, frames: BodyFrames) -> np.ndarray:
    """Body (frames, markers, 3) -> world coordinates; the exact inverse of ``to_body``."""
    c, s = _rotation(frames.heading)
    out = np.empty_like(body)
    out[..., 0] = c[:, None] * body[..., 0] - s[:, None] * body[..., 1]
    out[..., 1] = s[:, None] * body[..., 0] + c[:, None] * body[..., 1]
    out[..., 2] = body[..., 2]
    return out + frames.origin[:, None, :]


def direct_frames(positions: np.ndarray, marker_set: MarkerSet) -> BodyFrames:
    """Frames from C7 and the shoulders where all three are observed."""
    c7 = positions[:, marker_set.index(ORIGIN_MARKER)]
    across = positions[:, marker_set.index(RIGHT_SHOULDER)] - positions[:, marker_set.index(LEFT_SHOULDER)]
    span = np.hypot(across[:, 0], across[:, 1])
    heading = np.arctan2(across[:, 1], across[:, 0])
    bad = np.isnan(c7[:, 0]) | np.isnan(span) | (span < _MIN_SHOULDER_SPAN_MM)
    heading = np.where(bad, np.nan, heading)
    origin = np.where(bad[:, None], np.nan, c7)
    return BodyFrames(origin=origin, heading=heading)


def fit_frames(positions: np.ndarray, template_index: np.ndarray, template: np.ndarray) -> BodyFrames:
    """Rigid (heading + translation) fit of the visible template markers, per frame.

    ``template`` is (k, 3) body coordinates of the markers ``template_index``. Needs two or
    more visible template markers with distinct horizontal positions.
    """
    world = positions[:, template_index]  # (frames, k, 3)
    w = (~np.isnan(world[..., 0])).astype(np.float64)
    count = w.sum(axis=1)
    safe = np.where(count > 0, count, 1.0)
    world0 = np.nan_to_num(world)
    wc = (w[..., None] * world0).sum(axis=1) / safe[:, None]  # world centroid
    bc = (w[..., None] * template[None]).sum(axis=1) / safe[:, None]  # template centroid
    bw = template[None, :, :2] - bc[:, None, :2]
    ww = world0[..., :2] - wc[:, None, :2]
    a = (w * (bw[..., 0] * ww[..., 0] + bw[..., 1] * ww[..., 1])).sum(axis=1)
    b = (w * (bw[..., 0] * ww[..., 1] - bw[..., 1] * ww[..., 0])).sum(axis=1)
    heading = np.arctan2(b, a)
    c, s = np.cos(heading), np.sin(heading)
    origin = np.empty_like(wc)
    origin[:, 0] = wc[:, 0] - (c * bc[:, 0] - s * bc[:, 1])
    origin[:, 1] = wc[:, 1] - (s * bc[:, 0] + c * bc[:, 1])
    origin[:, 2] = wc[:, 2] - bc[:, 2]
    spread = (w * (bw**2).sum(axis=2)).sum(axis=1)
    bad = (count < 2) | (spread < 1.0) | (np.hypot(a, b) < 1e-9)
    return BodyFrames(origin=np.where(bad[:, None], np.nan, origin), heading=np.where(bad, np.nan, heading))


def _fill_in_time(frames: BodyFrames) -> BodyFrames:
    """Interpolate origin and (unwrapped) heading across frames where no fit was possible."""
    known = frames.known
    if known.all() or not known.any():
        return frames
    t = np.arange(len(known))
    tk = t[known]
    heading = np.interp(t, tk, np.unwrap(frames.heading[known]))
    origin = np.stack([np.interp(t, tk, frames.origin[known, i]) for i in range(3)], axis=1)
    return BodyFrames(origin=origin, heading=heading)


def estimate_frames(
    positions: np.ndarray,
    marker_set: MarkerSet,
    template_index: np.ndarray | None = None,
    template: np.ndarray | None = None,
) -> BodyFrames:
    """Body frames from what is observed: direct where possible, else a rigid torso fit,
    else interpolation in time between frames that have one."""
    frames = direct_frames(positions, marker_set)
    if template is not None and not frames.known.all():
        fitted = fit_frames(positions, template_index, template)
        use = ~frames.known & fitted.known
        frames = BodyFrames(
            origin=np.where(use[:, None], fitted.origin, frames.origin),
            heading=np.where(use, fitted.heading, frames.heading),
        )
    return _fill_in_time(frames)
