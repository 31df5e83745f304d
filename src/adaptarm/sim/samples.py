"""A memo of sampled references, for the runs of a sweep worker that share one reference.

A sweep's runs often differ only in the payload or the noise: they then sample the same
reference object at the same instants, and :meth:`Reference.sample_many` over thousands of
samples is the largest Python cost of a short native run. Inside :func:`memoized_samples`
the simulator takes its samples from :func:`sample_reference`, which keeps the last few
results by the reference object (held, so that its identity cannot be reused) and the bytes
of the instants. The arrays it returns are read-only, so that no run can change what the
next one reads. Outside the context nothing is kept and every call samples afresh.
"""

from __future__ import annotations

import hashlib
from typing import Any

import numpy as np

from adaptarm.base.memo import LRU, Slot, unchanging

__all__ = ["SampleMemo", "memoized_samples", "sample_reference"]


class SampleMemo:
    """The last ``size`` results of ``reference.sample_many(times)``, shared by a process's threads.

    Parameters
    ----------
    size : int
        How many (reference, instants) results are kept; the least recently used goes first.
    """

    def __init__(self, size: int = 4) -> None:
        self.size = int(size)
        self._lru = LRU(self.size)

    @property
    def hits(self) -> int:
        """Samples answered from the memo."""
        return self._lru.hits

    @property
    def misses(self) -> int:
        """Samples computed."""
        return self._lru.misses

    def sample(self, reference: Any, times: np.ndarray) -> tuple[np.ndarray, ...]:
        """``reference.sample_many(times)``, computed once per (reference, instants); read-only arrays."""
        t = np.ascontiguousarray(times, dtype=float)
        if t is times and unchanging(t):  # a worker's read-only instants: by identity
            return self._lru.get(
                (id(reference), id(t)), lambda: _read_only_samples(reference, t), held=(reference, t)
            )
        key = (id(reference), t.shape, hashlib.blake2b(t.tobytes(), digest_size=16).digest())
        return self._lru.get(key, lambda: _read_only_samples(reference, t), held=(reference,))


def _read_only_samples(reference: Any, t: np.ndarray) -> tuple[np.ndarray, ...]:
    out = tuple(np.array(a, dtype=float) for a in reference.sample_many(t))
    for a in out:
        a.setflags(write=False)
    return out


_active = Slot()


def memoized_samples(memo: SampleMemo | None = None):
    """Within the block, :func:`sample_reference` answers from ``memo`` (a new one by default).

    The memo is the process's: enter the block once, around the threads that share it (as
    :func:`adaptarm.studies.sweep.executor.run_batch` does), not in each thread.
    """
    return _active.holding(memo if memo is not None else SampleMemo())


def sample_reference(reference: Any, times: np.ndarray) -> tuple[np.ndarray, ...]:
    """``reference.sample_many(times)``: from the active memo inside :func:`memoized_samples`."""
    memo = _active.value
    if memo is None:
        return reference.sample_many(times)
    return memo.sample(reference, times)
