"""One pass of the adaptive filler's estimators over a take, started on the calling thread and
collected later, so that the validation pass and the real pass overlap on a helper thread.

The Gaussian (whose model the next pass starts from) and the ``inline`` members (affine) run
where the pass is started; the others (rigid, prior, placement, take PCA) go to a helper thread,
those that need no Gaussian first (the real pass's before anything else: the helper is free
until the validation pass's Gaussian is done). With ``InlineExecutor`` everything runs at
once on the calling thread. The members are independent, so the fills are identical either way.
The final combination also runs in two halves by marker, one on a helper (``combine_split``)."""

from __future__ import annotations

from collections.abc import Iterator
from concurrent.futures import Executor, Future, ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from mocap_core.adaptive.border_offsets import gap_borders, remove_border_offsets_at
from mocap_core.adaptive.ensemble import ErrorModel, Samples
from mocap_core.adaptive.members import Member, PassContext
from mocap_core.kernels.gaps import gap_ids
from mocap_core.take import Take


class InlineExecutor(Executor):
    """Runs each submitted call at once on the calling thread."""

    def submit(self, fn, /, *args, **kwargs) -> Future:
        future: Future = Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except Exception as error:  # re-raised by result(), as from a thread
            future.set_exception(error)
        return future


@contextmanager
def executor_for(n_threads: int) -> Iterator[Executor]:
    """A pool of ``n_threads - 1`` helper threads beside the calling one, or inline for 1. On
    an error in the block, the helpers' queued calls are cancelled, not run to the end."""
    if n_threads < 1:
        raise ValueError(f"n_threads must be at least 1, got {n_threads}")
    if n_threads == 1:
        yield InlineExecutor()
        return
    pool = ThreadPoolExecutor(max_workers=n_threads - 1, thread_name_prefix="adaptive")
    try:
        yield pool
    except BaseException:
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown(wait=True)


def held_samples(observed: np.ndarray, wanted: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """(frames, markers) of the samples a pass keeps its members' estimates at, in ``np.nonzero``
    order: every missing sample, or with ``wanted``, those and the first and last sample of
    their gaps (the border offsets read them)."""
    missing = ~observed
    if wanted is None:
        return np.nonzero(missing)
    keep = wanted & missing
    gaps = gap_ids(missing)
    wanted_gap = np.zeros(int(gaps.max()) + 2, dtype=bool)  # the last entry: outside any gap (-1)
    wanted_gap[gaps[keep]] = True
    edge = np.ones((1, observed.shape[1]), dtype=bool)
    borders = missing & (np.vstack([edge, observed[:-1]]) | np.vstack([observed[1:], edge]))
    return np.nonzero(keep | (borders & wanted_gap[gaps]))


def held_estimate(member: Member, filler, context: PassContext, frames: np.ndarray, markers: np.ndarray):
    """``member.estimate`` at the samples (``frames``, ``markers``) only: (s, 3) and (s,) or None."""
    estimate, guide = member.estimate(filler, context)
    return estimate[frames, markers], None if guide is None else guide[frames, markers]


@dataclass(frozen=True)
class PassResult:
    """Every member's estimates of one pass at the samples it holds (``held_samples``), stacked in member order."""

    names: tuple[str, ...]  # the members, in the order of the rows below
    frames: np.ndarray  # (s,) the samples held, in ``np.nonzero`` order
    markers: np.ndarray  # (s,)
    estimates: np.ndarray  # (K, s, 3) NaN where a member has none
    guides: np.ndarray  # (K, s) per-sample guides (NaN = none)
    std: np.ndarray  # (frames, markers) the Gaussian's model std
    model: object  # the Gaussian's fitted pose model

    def index(self, t: np.ndarray, i: np.ndarray) -> np.ndarray:
        """The rows of the samples (frames ``t``, markers ``i``), which the pass must hold."""
        width = self.std.shape[1]
        held = self.frames * width + self.markers
        at = np.minimum(np.searchsorted(held, t * width + i), max(len(held) - 1, 0))
        if len(t) and not (len(held) and np.array_equal(held[at], t * width + i)):
            raise ValueError("PassResult: asked for samples that the pass does not hold")
        return at

    def at(self, t: np.ndarray, i: np.ndarray) -> np.ndarray:
        """(K, s, 3) the members' estimates at the samples (frames ``t``, markers ``i``)."""
        return self.estimates[:, self.index(t, i)]

    def samples(self, t: np.ndarray, i: np.ndarray, bins: np.ndarray, scale=None, gaps=None) -> Samples:
        """The estimates at the samples (frames ``t``, markers ``i``) with their ``bins`` (frames, markers)."""
        rows = self.index(t, i)
        return Samples(self.estimates[:, rows], bins[t, i], i, self.guides[:, rows], scale, gaps)

    def dense(self, estimates: np.ndarray) -> np.ndarray:
        """(frames, markers, 3) ``estimates`` (s, 3) at the held samples, NaN elsewhere."""
        out = np.full((*self.std.shape, 3), np.nan)
        out[self.frames, self.markers] = estimates
        return out


@dataclass
class PendingPass:
    """A started pass: the Gaussian's model and std, every member's (estimate, guide or None) at the
    samples held (``held_samples``) as a future, by member name in the filler's member order."""

    take: Take
    model: object  # the Gaussian's fitted pose model
    std: np.ndarray  # (frames, markers) the Gaussian's model std
    members: dict[str, Future] | None  # None once collected (``result``)
    held: tuple[np.ndarray, np.ndarray]  # (frames, markers) of the samples held
    offset_frames: float | None = None  # each member's border offsets decay over this many frames

    def result(self, guides: bool = True) -> PassResult:
        """The members' estimates at the samples held (with ``offset_frames``,
        ``adaptive.border_offsets`` applied) and guides (all NaN without ``guides``). Collects
        the pass once: the futures are let go, so that their estimates live in the stack only."""
        if self.members is None:
            raise RuntimeError("PendingPass.result: the pass was collected already")
        names, futures, self.members = tuple(self.members), list(self.members.values()), None
        frames, markers = self.held
        estimates = np.empty((len(futures), len(frames), 3))
        guide = []
        for k, future in enumerate(futures):
            estimates[k], member_guide = future.result()
            guide.append(member_guide)
        del futures
        if self.offset_frames is not None:  # before the error model sees them, in both passes
            borders = gap_borders(self.take.positions, self.take.observed)
            width = self.take.n_markers
            at = np.searchsorted(borders.frames * width + borders.markers, frames * width + markers)
            remove_border_offsets_at(estimates, at, borders, self.offset_frames)
        if not guides:
            stacked = np.full((len(guide), len(frames)), np.nan)
        else:
            stacked = np.stack([np.full(len(frames), np.nan) if g is None else g for g in guide])
        return PassResult(names, frames, markers, estimates, stacked, self.std, self.model)


def combine_split(pool: Executor, error_model: ErrorModel, samples: Samples) -> tuple[np.ndarray, np.ndarray]:
    """``error_model.combine`` of the samples, those of every other marker (by sample count) on
    ``pool``. A sample's combination depends on its own gap only, so the halves equal the whole
    up to round-off, provided no gap holds samples of two markers (``kernels.gaps.gap_ids``)."""
    counts = np.bincount(samples.markers)
    on_helper = np.zeros(len(counts), dtype=bool)
    on_helper[np.argsort(-counts, kind="stable")[1::2]] = True
    here, there = np.flatnonzero(~on_helper[samples.markers]), np.flatnonzero(on_helper[samples.markers])
    if not len(there):  # one marker (or none): nothing to share
        return error_model.combine(samples)
    helped = pool.submit(lambda: error_model.combine(samples.rows(there)))
    n = len(samples.bins)
    combined, variance = np.empty((n, 3)), np.empty(n)
    for rows, (rows_combined, rows_variance) in (
        (here, error_model.combine(samples.rows(here))),
        (there, helped.result()),
    ):
        combined[rows], variance[rows] = rows_combined, rows_variance
    return combined, variance
