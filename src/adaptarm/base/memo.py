"""What a sweep worker derives once from the objects its runs share (robots, models, references).

A sweep's runs rebuild the same robot, controller gains and native models from the same
sections; the objects themselves come from the worker's
:class:`~adaptarm.scenario.cache.BuildCache`, so that they are the same objects run after
run. Inside :func:`memoizing` (entered by ``BuildCache.active``), :func:`memoized` answers a
pure function of such objects from a :class:`Memo`: its key names the objects by identity
and holds them with the value (so that an identity cannot be reused by another object while
the entry lives) and adds every other input by value. Outside the block nothing is kept and
every call computes afresh, so that a single run behaves as it always did.

The objects named by identity must not change: a :class:`~adaptarm.model.robots.Robot` and
its Pinocchio models are immutable by contract, and the memo's sampled references are
read-only arrays.
"""

from __future__ import annotations

import contextlib
import operator
import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable, Iterator
from typing import Any

__all__ = ["active", "LRU", "Memo", "memoized", "memoizing", "Slot", "unchanging"]


class LRU:
    """A small least-recently-used map, safe to share between threads.

    Parameters
    ----------
    size : int
        Entries kept; the least recently used goes first.
    """

    def __init__(self, size: int) -> None:
        self.size = int(size)
        self.hits = 0
        self.misses = 0
        self._d: OrderedDict[Any, tuple[tuple, Any]] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: Hashable, make: Callable[[], Any], held: tuple = ()) -> Any:
        """The value of ``key``, made by ``make()`` (outside the lock) on a miss.

        ``held`` are the objects whose ``id`` the key contains: kept with the value, and a hit
        only when the entry holds these very objects.
        """
        with self._lock:
            hit = self._d.get(key)
            if hit is not None and len(hit[0]) == len(held) and all(map(operator.is_, hit[0], held)):
                self._d.move_to_end(key)
                self.hits += 1
                return hit[1]
        value = make()
        with self._lock:
            self.misses += 1
            self._d[key] = (held, value)
            while len(self._d) > self.size:
                self._d.popitem(last=False)
        return value


class Memo:
    """One :class:`LRU` per kind of derived value, so that one kind cannot evict another's entries.

    Parameters
    ----------
    size : int
        Entries kept per kind.
    """

    def __init__(self, size: int = 8) -> None:
        self.size = int(size)
        self._kinds: dict[str, LRU] = {}
        self._lock = threading.Lock()

    def get(self, kind: str, objects: tuple, key: Hashable, make: Callable[[], Any]) -> Any:
        """``make()`` once per (``kind``, identities of ``objects``, ``key``)."""
        with self._lock:
            lru = self._kinds.get(kind)
            if lru is None:
                lru = self._kinds[kind] = LRU(self.size)
        return lru.get((tuple(map(id, objects)), key), make, held=tuple(objects))

    def stats(self) -> dict[str, dict[str, int]]:
        """Hits and misses per kind."""
        with self._lock:
            return {k: {"hits": c.hits, "misses": c.misses} for k, c in self._kinds.items()}


class Slot:
    """A process-wide value that a ``with slot.holding(value):`` block sets and then restores.

    What the threads of one process share (a worker's memo, its build cache): set it once,
    around the threads, not in each thread.
    """

    def __init__(self) -> None:
        self.value: Any = None

    @contextlib.contextmanager
    def holding(self, value: Any) -> Iterator[Any]:
        """Within the block, ``self.value`` is ``value``; the previous value afterwards."""
        previous, self.value = self.value, value
        try:
            yield value
        finally:
            self.value = previous


_active = Slot()


def memoizing(memo: Memo | None = None):
    """Within the block, :func:`memoized` answers from ``memo`` (a new one by default).

    The memo is the process's: enter the block once, around the threads that share it.
    """
    return _active.holding(memo if memo is not None else Memo())


def unchanging(array: Any) -> bool:
    """Whether a NumPy array may be named by identity: read-only and owning its data (not a
    read-only view of an array that someone else may still write)."""
    return array.base is None and not array.flags.writeable


def active() -> Memo | None:
    """The memo of the enclosing :func:`memoizing` block, or ``None`` outside one."""
    return _active.value


def memoized(kind: str, objects: tuple, key: Hashable, make: Callable[[], Any]) -> Any:
    """``make()``, from the active memo inside :func:`memoizing` (else computed afresh).

    Parameters
    ----------
    kind : str
        What is derived (one name per function).
    objects : tuple
        The immutable objects it is derived from, by identity.
    key : hashable
        Every other input, by value (floats, tuples, the bytes of arrays).
    make : callable
        Computes the value. What it returns is shared by every run that hits the entry: it
        must not be changed (return read-only arrays, or copy on the way out).
    """
    memo = _active.value
    if memo is None:
        return make()
    return memo.get(kind, objects, key, make)
