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

from mocap_core.adaptive.border_offsets import gap_borders, remove_border_offsets
from mocap_core.adaptive.ensemble import ErrorModel, Samples
from mocap_core.adaptive.members import GaussianEstimate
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


@dataclass(frozen=True)
class PassResult:
    """Every member's estimates of one pass, stacked in member order."""

    names: tuple[str, ...]  # the members, in the order of the rows below
    estimates: np.ndarray  # (K, frames, markers, 3) NaN where observed or where a member has none
    guides: np.ndarray  # (K, frames, markers) per-sample guides (NaN = none)
    std: np.ndarray  # (frames, markers) the Gaussian's model std
    model: object  # the Gaussian's fitted pose model

    def samples(self, t: np.ndarray, i: np.ndarray, bins: np.ndarray, scale=None, gaps=None) -> Samples:
        """The estimates at the samples (frames ``t``, markers ``i``) with their ``bins`` (frames, markers)."""
        return Samples(self.estimates[:, t, i], bins[t, i], i, self.guides[:, t, i], scale, gaps)


@dataclass
class PendingPass:
    """A started pass: the Gaussian's estimate now, every member's (estimate, guide or None)
    as a future, by member name in the filler's member order."""

    take: Take
    gaussian: GaussianEstimate
    members: dict[str, Future]
    offset_frames: float | None = None  # each member's border offsets decay over this many frames

    @property
    def model(self) -> object:
        return self.gaussian.model

    def result(self, guides: bool = True) -> PassResult:
        """The members' estimates of the missing samples (with ``offset_frames``,
        ``adaptive.border_offsets`` applied) and guides (all NaN without ``guides``)."""
        observed = self.take.observed
        out, guide = [], []
        for future in self.members.values():
            estimate, member_guide = future.result()
            out.append(np.where(observed[..., None], np.nan, estimate))
            guide.append(member_guide)
        estimates = np.stack(out)
        if self.offset_frames is not None:  # before the error model sees them, in both passes
            remove_border_offsets(estimates, gap_borders(self.take.positions, observed), self.offset_frames)
        if not guides:
            stacked = np.full((len(out), *observed.shape), np.nan)
        else:
            stacked = np.stack([np.full(observed.shape, np.nan) if g is None else g for g in guide])
        return PassResult(tuple(self.members), estimates, stacked, self.gaussian.std, self.gaussian.model)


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
