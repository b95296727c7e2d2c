"""Parsers of the Siconos data format, and the consistency of the shared case set."""

import re

import numpy as np
import pytest

from nonsmooth import ProblemError, natural_residual
from nonsmooth.siconos_data import read_lcp, read_relay

from onestep_cases import CASES, data_dir, is_p_matrix

LCP = data_dir() / "lcp"
RELAY = data_dir() / "relay"


@pytest.mark.parametrize("name", ["lcp_deudeu", "lcp_trivial", "lcp_ortiz"])
def test_sparse_block_storage_gives_the_dense_matrix(name):
    M_dense, q_dense = read_lcp(LCP / f"{name}.dat")
    M_block, q_block = read_lcp(LCP / f"{name}_block.dat")
    assert np.array_equal(M_dense, M_block)
    assert np.array_equal(q_dense, q_block)


def test_dense_storage_is_column_major():
    M, q = read_lcp(LCP / "lcp_CPS_2.dat")  # Cottle–Pang–Stone Example 4.4.7
    assert M.tolist() == [[0, -1, 2], [2, 0, -2], [-1, 1, 0]]
    assert q.tolist() == [-3, 6, -1]
    z = np.array([0.0, 1.0, 3.0])
    assert natural_residual(M, q, np.zeros(3), np.full(3, np.inf), z) == 0.0
    M, _ = read_lcp(LCP / "lcp_ortiz.dat")  # first text line (3, -1, 0, 0) is the first column
    assert M[:, 0].tolist() == [3, -1, 0, 0] and M[0].tolist() == [3, 1, 0, -1]


def test_every_file_parses_with_the_size_the_readme_gives():
    sizes = {"lcp_CPS_1": 2, "lcp_CPS_3": 4, "lcp_mmc": 26, "lcp_tobenna": 40, "lcp_trivial_block": 9}
    for path in sorted(LCP.glob("*.dat")):
        M, q = read_lcp(path)
        assert M.shape == (q.size, q.size)
        assert sizes.get(path.stem, q.size) == q.size
    assert len(list(LCP.glob("*.dat"))) == 20


def test_relay_files_have_bounds():
    M, q, lb, ub = read_relay(RELAY / "relay_2x2.dat")
    assert M.tolist() == [[1, 0], [0, 1]] and q.tolist() == [-0.5, 0.5]
    assert lb.tolist() == [-1, -1] and ub.tolist() == [1, 1]
    M, q, lb, ub = read_relay(RELAY / "step_4x4.dat")  # its q holds the tokens '-5.0e-00' and '5.0e-0'
    assert q.tolist() == [-5, -0.5, 0.5, 5] and lb.tolist() == [0.1] * 4
    for path in sorted(RELAY.glob("*.dat")):
        M, q, lb, ub = read_relay(path)
        assert M.shape == (q.size, q.size) and np.all(lb <= ub)


def _write(tmp_path, text, name="bad.dat"):
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.parametrize("text, token, what", [
    # q truncated: the file ends
    ("2\n0\n2\n2\n2 2\n1 0\n0 1\n-1\n", 11, "2 reals for q from token 11, but the file ends"),
    ("2\n0\n2\n2\n2 2\n1 0\nx 1\n-1 -1\n", 9, "a real (entry 3 of the dense matrix"),
    ("2\n2\n2\n2\n", 2, "CSparse (2) is not supported"),
    ("2\n0\n3\n3\n3 3\n", 4, "a 2 x 2 matrix"),
    ("2.5\n", 1, "the problem size n (an integer)"),
    ("2\n0\n2\n2\n2 3\n", 6, "repeat size0, size1"),
    # SBM: the block number before the block values must be 0, here it is 5
    ("2\n1\n2\n2\n1\n1\n1\n2\n2\n2\n1\n0 1\n0\n5\n1 0 0 1\n-1 -1\n", 15, "the block number 0"),
    ("2\n1\n2\n2\n1\n1\n1\n3\n", 8, "blocksize0 to increase strictly up to 2"),
])
def test_malformed_files_name_the_file_and_token(tmp_path, text, token, what):
    path = _write(tmp_path, text)
    with pytest.raises(ProblemError) as info:
        read_lcp(path)
    msg = str(info.value)
    assert str(path) in msg and what in msg
    assert re.search(rf"token {token}\b", msg), msg


def test_missing_file_is_a_problem_error(tmp_path):
    with pytest.raises(ProblemError, match="cannot read"):
        read_lcp(tmp_path / "nope.dat")


def test_relay_reader_checks_bounds(tmp_path):
    path = _write(tmp_path, "1\n0\n1\n1\n1 1\n1\n0\n1\n-1\n")
    with pytest.raises(ProblemError, match="lb\\[0\\] = 1.0 exceeds ub\\[0\\] = -1.0"):
        read_relay(path)


def test_trailing_text_is_ignored():
    M, q = read_lcp(LCP / "lcp_exp_murty.dat")  # ends with '# from Murty (1988) chapter 6'
    assert q.tolist() == [-1] * 6 and M[0].tolist() == [1, 2, 2, 2, 2, 2]


@pytest.mark.parametrize("case", CASES, ids=lambda c: c.name)
def test_case_data_is_consistent(case):
    """Every listed solution solves its problem; 'unique' is claimed only for P-matrices."""
    for s in case.solutions:
        assert natural_residual(case.M, case.q, case.lb, case.ub, s) <= max(1e-12, case.rtol * 1e-5)
    if case.unique:
        assert is_p_matrix(case.M)
    assert case.feasible or not case.solutions


# -- bounded work and wrapped errors (issue 14) -------------------------------------------------------------------


def _sparse_header(n: int) -> str:
    """A sparse-block matrix of one n × n block, without its reals: what made the reader allocate n² floats."""
    return f"{n}\n1 {n} {n}\n1 1 1\n{n}\n{n}\n2 1\n0 1\n0\n0\n" + "1.0 " * 10_000


def test_a_small_file_cannot_allocate_a_huge_matrix(tmp_path):
    import tracemalloc

    path = tmp_path / "big.dat"
    path.write_text(_sparse_header(20_000))  # 40 KB claiming a 20000 x 20000 matrix (3.2 GB)
    assert path.stat().st_size < 60_000
    tracemalloc.start()
    try:
        with pytest.raises(ProblemError, match=r"max_size = 4096"):
            read_lcp(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 50e6
    path.write_text(_sparse_header(12_000))  # within the caller's max_size, more than the file's tokens
    with pytest.raises(ProblemError, match="number of tokens in the file"):
        read_lcp(path, max_size=20_000)


@pytest.mark.skipif(not __import__("os").path.exists("/dev/zero"), reason="no /dev/zero here")
def test_an_endless_file_is_refused_after_max_bytes():
    with pytest.raises(ProblemError, match="larger than max_bytes = 1000"):
        read_lcp("/dev/zero", max_bytes=1000)
    with pytest.raises(ProblemError, match="larger than max_bytes"):
        read_relay("/dev/zero")


def test_binary_and_overflowing_files_raise_problem_error(tmp_path):
    binary = tmp_path / "binary.dat"
    binary.write_bytes(b"2\n0 2 2 2 2\n\xff\xfe 1 0 1\n")
    with pytest.raises(ProblemError, match="not a text file"):
        read_lcp(binary)
    nul = tmp_path / "nul.dat"
    nul.write_bytes(b"1\n0 1 1 1 1\n2\x00\n1\n")
    with pytest.raises(ProblemError, match="NUL"):
        read_lcp(nul)
    huge = tmp_path / "huge.dat"
    n = 10 ** 20  # int64 overflow in the block-size arrays before
    huge.write_text(f"{n}\n1 {n} {n}\n1 1 1\n{n}\n{n}\n2 1\n0 1\n0\n0\n1.0\n")
    with pytest.raises(ProblemError, match="max_size"):
        read_lcp(huge)
    with pytest.raises(ProblemError, match="number of tokens"):
        read_lcp(huge, max_size=n)  # the caller's own limit is checked against the file too
    assert read_lcp(LCP / "lcp_CPS_2.dat", max_size=3)[0].shape == (3, 3)


@pytest.mark.parametrize("option, value", [("max_bytes", 0), ("max_bytes", 1.5), ("max_size", -1), ("max_size", "9")])
def test_limits_are_validated_by_name(option, value):
    with pytest.raises(ProblemError, match=option):
        read_lcp(LCP / "lcp_CPS_2.dat", **{option: value})
