r"""Reused memory for the records of long runs.

A run's record (:class:`~nonsmooth.methods.timestepping.Recorder`) is one float64 block, ≈ 80 bytes per
kept step: the Watt governor's 300 000 steps all kept write 25 MB. Memory fresh from the kernel costs a
page fault at its first touch, and on the development VM those faults cost more than the run itself
(Watt, every step kept: 8.7–9.2 ms a call without faults, 12–39 ms with 350–970 of them, in one
process); whether the allocator reuses a freed block or gives it back to the system changes from call
to call. :func:`take` keeps the last few large blocks and hands one out again once nothing refers to
it — no array of a result is a view of it any more — so equal runs in a row (a sweep, a benchmark, a
script's loop) write into memory that is already mapped.

The memory the pool keeps that no result uses any more is bounded (:data:`FREE_BYTES`); :func:`clear`
gives it back at once.
"""

from __future__ import annotations

import sys
import threading

import numpy as np

#: Blocks of at least this many bytes are pooled; smaller ones are plain allocations, which malloc serves from
#: memory it has (glibc's mmap threshold starts at 128 KiB). The diode bridge's 5 000 kept steps (625 KB) were
#: fresh memory in some calls: 150 page faults, 0.9 → 1.5 ms a call; 1 MiB had been the bound before.
MIN_BYTES = 128 << 10
#: Larger blocks are not pooled (a run that long spends far more time stepping than faulting).
MAX_BYTES = 64 << 20
#: At most this many bytes of pooled blocks that no array uses, checked when a new block is added: beyond
#: it the oldest free ones are dropped.
#: (The blocks in use are the results' own memory, alive whatever the pool does.) A benchmark that
#: interleaves six long configurations keeps ≈ 190 MB of records in flight.
FREE_BYTES = 256 << 20
#: At most this many blocks, in use or not (the oldest leaves; one in use lives on with its arrays).
MAX_BLOCKS = 32

_POOL: list[np.ndarray] = []  # the least recently taken first
_LOCK = threading.Lock()


def _count(seq: list, i: int) -> int:
    """``sys.getrefcount`` of ``seq[i]``: the list's reference, the others, and however the call counts its argument."""
    return sys.getrefcount(seq[i])


#: Reference counts tell when a block is free. What a list's only reference reads as, measured the way
#: :func:`_is_free` measures (interpreters differ in whether the argument itself is counted). Without
#: reference counts, or with the GIL off (counts split between threads), records are plain allocations.
_FREE_COUNT = _count([np.empty(1)], 0) if hasattr(sys, "getrefcount") else None
_COUNTED = _FREE_COUNT is not None and getattr(sys, "_is_gil_enabled", lambda: True)()


def _is_free(i: int) -> bool:
    """Whether the pool holds the only reference to its block ``i`` (numpy's views refer to the owner)."""
    return _count(_POOL, i) == _FREE_COUNT


def take(words: int) -> np.ndarray:
    """An uninitialised float64 array of ``words`` elements: a free pooled block of that size, or a new one.

    A block is free when the pool holds the only reference to it: numpy's views refer to the array that
    owns their memory, so while any field of a result made from it lives, the block is not handed out.
    """
    if not _COUNTED or not MIN_BYTES <= 8 * words <= MAX_BYTES:
        return np.empty(words)
    with _LOCK:  # threads running simulate at once: a block is taken by one of them
        for i in range(len(_POOL)):
            if _POOL[i].size == words and _is_free(i):
                block = _POOL.pop(i)
                _POOL.append(block)
                return block
        block = np.empty(words)
        _POOL.append(block)
        _trim()
        return block


def _trim() -> None:
    """Drop the oldest blocks beyond :data:`MAX_BLOCKS`, then the oldest free ones beyond :data:`FREE_BYTES`."""
    del _POOL[:max(0, len(_POOL) - MAX_BLOCKS)]
    free = [i for i in range(len(_POOL)) if _is_free(i)]
    excess = sum(_POOL[i].nbytes for i in free) - FREE_BYTES
    drop = set()
    for i in free:
        if excess <= 0:
            break
        drop.add(i)
        excess -= _POOL[i].nbytes
    _POOL[:] = [b for i, b in enumerate(_POOL) if i not in drop]


def pooled_bytes() -> tuple[int, int]:
    """``(in use, free)``: bytes of the pooled blocks that arrays use, and of those no array uses."""
    with _LOCK:
        free = sum(_POOL[i].nbytes for i in range(len(_POOL)) if _is_free(i))
        return sum(b.nbytes for b in _POOL) - free, free


def release_free() -> None:
    """Drop the pooled blocks no array uses (before a record too large to pool: its memory counts)."""
    with _LOCK:
        _POOL[:] = [_POOL[i] for i in range(len(_POOL)) if not _is_free(i)]


def clear() -> None:
    """Drop the pool's blocks: their memory goes back as soon as no array uses it."""
    with _LOCK:
        _POOL.clear()
