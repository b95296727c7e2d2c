"""The reused record blocks: handed out again only when no array uses them, and bounded."""

import numpy as np
import pytest

import nonsmooth as ns
from nonsmooth.methods import blocks

pytestmark = pytest.mark.skipif(not blocks._COUNTED, reason="no reference counts to trust here (no GIL or no "
                                                            "sys.getrefcount): records are plain allocations")


@pytest.fixture(autouse=True)
def empty_pool():
    blocks.clear()
    yield
    blocks.clear()


def owner(a):
    while a.base is not None:
        a = a.base
    return a


WORDS = (2 << 20) // 8  # 2 MiB: pooled


def test_a_block_is_reused_only_once_no_view_of_it_lives():
    a = blocks.take(WORDS)
    address = a.ctypes.data
    view = a[10:20]
    del a
    b = blocks.take(WORDS)
    assert not np.shares_memory(b, view)  # a view keeps its block out of the pool's hands
    del view
    c = blocks.take(WORDS)
    assert c.ctypes.data == address and c.size == WORDS
    assert blocks.take(WORDS + 1).ctypes.data not in (address, b.ctypes.data)  # only the same size is reused
    small = blocks.take(100)
    assert blocks.pooled_bytes() == (2 * 8 * WORDS, 8 * (WORDS + 1))  # b and c in use; small blocks not pooled
    del small


def test_the_free_blocks_kept_are_bounded(monkeypatch):
    monkeypatch.setattr(blocks, "FREE_BYTES", 5 << 20)
    taken = [blocks.take(WORDS + k) for k in range(4)]  # 4 blocks of 2 MiB, all in use: all kept
    assert blocks.pooled_bytes() == (sum(t.nbytes for t in taken), 0)
    del taken
    fifth = blocks.take(WORDS + 10)  # a fifth size: the oldest free blocks leave until at most 5 MiB are free
    in_use, free = blocks.pooled_bytes()
    assert in_use == fifth.nbytes and 4 << 20 <= free <= 5 << 20
    del fifth
    monkeypatch.setattr(blocks, "MAX_BLOCKS", 2)
    kept = [blocks.take(WORDS + 20 + k) for k in range(3)]
    assert sum(blocks.pooled_bytes()) == kept[1].nbytes + kept[2].nbytes


def test_long_runs_in_a_row_never_share_a_live_result_memory():
    """A run's record reuses the block of a result that is gone, never one a result still holds."""
    p = ns.get_problem("watt", t_span=(0.0, 2.0))
    r1 = ns.simulate(p, h=1e-4)  # 20 001 kept steps: a 1.6 MB record, pooled
    assert 8 * owner(r1.x).size >= blocks.MIN_BYTES
    first = r1.x.copy()
    r2 = ns.simulate(p, x0=p.x0 + 0.1, h=1e-4)
    assert not np.shares_memory(owner(r1.x), owner(r2.x))
    np.testing.assert_array_equal(r1.x, first)  # r2 did not write into r1
    address = owner(r1.x).ctypes.data
    second = r2.x.copy()
    del r1
    r3 = ns.simulate(p, h=1e-4)
    assert owner(r3.x).ctypes.data == address  # r1's block, mapped already
    np.testing.assert_array_equal(r3.x, first)  # the same run gives the same result in reused memory
    np.testing.assert_array_equal(r2.x, second)
    for name in ("t", "lam", "y", "mode", "residual", "iterations", "newton_iterations", "ambiguous"):
        assert owner(getattr(r3, name)) is owner(r3.x)


def test_a_record_too_large_to_pool_releases_the_free_blocks():
    kept = blocks.take(WORDS)
    blocks.take(WORDS + 1)  # dropped at once: free
    assert blocks.pooled_bytes() == (kept.nbytes, 8 * (WORDS + 1))
    grid = ns.methods.timestepping.Grid.build((0.0, 1.0), 1e-6)  # 10^6 kept steps of n = 3: ~80 MB, not pooled
    ns.methods.timestepping.Recorder.check_fits(grid, 1, None, 3, 1)
    assert blocks.pooled_bytes() == (kept.nbytes, 0)  # the block in use stays


def test_runs_on_threads_each_get_their_own_block():
    """Threads running simulate at once: every live result has its own memory and its own (correct) values."""
    from concurrent.futures import ThreadPoolExecutor

    p = ns.get_problem("watt", t_span=(0.0, 2.0))
    starts = [p.x0 + 0.05 * k for k in range(6)]
    expected = [ns.simulate(p, x0=x0, h=1e-4).x[-1].copy() for x0 in starts]
    with ThreadPoolExecutor(max_workers=3) as pool:
        results = list(pool.map(lambda x0: ns.simulate(p, x0=x0, h=1e-4), starts * 2))
    owners = [owner(r.x) for r in results]
    assert len({id(o) for o in owners}) == len(results)
    assert not any(np.shares_memory(a, b) for i, a in enumerate(owners) for b in owners[i + 1:])
    for k, r in enumerate(results):
        np.testing.assert_array_equal(r.x[-1], expected[k % len(starts)])
