"""Readers for the Siconos test-problem format (LCP and relay files).

A file is a stream of whitespace-separated tokens (the C reader uses ``fscanf``)::

    n
    <NumericsMatrix M>
    q_1 … q_n
    [lb_1 … lb_n  ub_1 … ub_n]     (relay files only)
    <free text, ignored>

A NumericsMatrix starts ``storageType size0 size1``:

* ``0`` (dense): ``size0 size1`` again, then ``size0·size1`` reals in
  **column-major** order (each text line of the file is a column of ``M``);
* ``1`` (sparse block, block-CSR): ``nbblocks blocknumber0 blocknumber1``, the
  cumulative block-row ends ``blocksize0[0..blocknumber0)``, the cumulative
  block-column ends ``blocksize1[0..blocknumber1)``, ``filled1 filled2``, the
  block-row pointers ``index1_data[0..filled1)``, the block-column indices
  ``index2_data[0..filled2)``, then for each block ``k`` in storage order the
  integer ``k`` followed by its ``nr·nc`` reals in column-major order.

Any other storage type (``2`` = CSparse) is rejected. Every malformed input
raises :class:`~nonsmooth.errors.ProblemError` naming the file and the token
position (1-based).

The work is bounded by the file, not by what it claims: at most ``max_bytes``
(default :data:`MAX_FILE_BYTES`) are read (``/dev/zero`` is refused after them, not
read until memory runs out), the text must be ASCII/UTF-8, and the problem size
``n`` may not exceed ``max_size`` (default :data:`MAX_SIZE`) nor the number of tokens
in the file (``q`` alone needs ``n`` of them) — so a 40 KB file cannot make the
sparse-block reader allocate a 3 GB matrix.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ._validate import positive_int
from .errors import ProblemError

#: Largest file read (bytes); the Siconos test problems are below 1 MB.
MAX_FILE_BYTES = 64 * 2 ** 20
#: Largest problem size ``n`` (a dense ``n × n`` matrix of 4096 is 128 MB).
MAX_SIZE = 4096


class _Tokens:
    """Sequential reader over the tokens of one file, with positioned errors."""

    def __init__(self, path: Path, max_bytes: int = MAX_FILE_BYTES):
        self.path = path
        try:
            with open(path, "rb") as fh:  # in chunks: no max_bytes buffer for a small file
                chunks, size = [], 0
                while size <= max_bytes:
                    chunk = fh.read(min(1 << 20, max_bytes + 1 - size))
                    if not chunk:
                        break
                    chunks.append(chunk)
                    size += len(chunk)
                data = b"".join(chunks)
        except OSError as exc:
            raise ProblemError(f"cannot read Siconos data file {str(path)!r}: {exc}") from None
        if len(data) > max_bytes:
            raise ProblemError(f"{path}: larger than max_bytes = {max_bytes} bytes; not a Siconos data file "
                               f"(or pass a larger max_bytes)")
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise ProblemError(f"{path}: not a text file (byte {exc.start + 1} is not UTF-8: "
                               f"{data[exc.start:exc.start + 1]!r})") from None
        if "\x00" in text:
            raise ProblemError(f"{path}: not a text file (byte {text.index(chr(0)) + 1} is NUL)")
        self.items = text.split()
        self.pos = 0

    def error(self, what: str, pos: int | None = None) -> ProblemError:
        pos = self.pos if pos is None else pos
        if pos >= len(self.items):
            return ProblemError(f"{self.path}: expected {what} at token {pos + 1}, "
                                f"but the file ends after {len(self.items)} tokens")
        return ProblemError(f"{self.path}: token {pos + 1} ({self.items[pos]!r}): expected {what}")

    def next(self, what: str) -> str:
        if self.pos >= len(self.items):
            raise self.error(what)
        tok = self.items[self.pos]
        self.pos += 1
        return tok

    def integer(self, what: str, *, low: int = 0) -> int:
        tok = self.next(what)
        try:
            val = int(tok)
        except ValueError:
            raise self.error(f"{what} (an integer)", self.pos - 1) from None
        if val < low:
            raise self.error(f"{what} (an integer >= {low})", self.pos - 1)
        return val

    def reals(self, count: int, what: str) -> np.ndarray:
        start = self.pos
        if start + count > len(self.items):
            raise ProblemError(f"{self.path}: expected {count} reals for {what} from token {start + 1}, "
                               f"but the file ends after {len(self.items)} tokens")
        try:
            vals = np.array([float(t) for t in self.items[start:start + count]], dtype=float)
        except ValueError:
            for k, tok in enumerate(self.items[start:start + count]):
                try:
                    float(tok)
                except ValueError:
                    raise self.error(f"a real (entry {k + 1} of {what})", start + k) from None
            raise  # pragma: no cover
        if not np.all(np.isfinite(vals)):
            k = int(np.argmin(np.isfinite(vals)))
            raise self.error(f"a finite real (entry {k + 1} of {what})", start + k)
        self.pos += count
        return vals


def _cumulative(tokens: _Tokens, count: int, what: str, total: int) -> np.ndarray:
    """Cumulative block ends: strictly increasing, the last equal to ``total``; returns the starts+end."""
    ends = [tokens.integer(f"{what}[{i}]", low=1) for i in range(count)]
    if any(b <= a for a, b in zip(ends, ends[1:])) or (ends and ends[-1] != total):
        raise tokens.error(f"{what} to increase strictly up to {total}, got {ends}", tokens.pos - 1)
    return np.array([0, *ends], dtype=int)


def _read_matrix(tokens: _Tokens, n: int) -> np.ndarray:
    """A serialised NumericsMatrix of shape (n, n)."""
    storage_pos = tokens.pos
    storage = tokens.integer("the matrix storage type (0 dense, 1 sparse block)")
    size0 = tokens.integer("the matrix row count size0", low=1)
    size1 = tokens.integer("the matrix column count size1", low=1)
    if (size0, size1) != (n, n):
        raise tokens.error(f"a {n} x {n} matrix (the problem size), got size0, size1 = {size0}, {size1}",
                           tokens.pos - 1)
    if storage == 0:
        again = (tokens.integer("size0 repeated"), tokens.integer("size1 repeated"))
        if again != (size0, size1):
            raise tokens.error(f"the dense header to repeat size0, size1 = {size0}, {size1}, got {again}",
                               tokens.pos - 1)
        vals = tokens.reals(size0 * size1, "the dense matrix (column-major)")
        return np.ascontiguousarray(vals.reshape(size1, size0).T)
    if storage != 1:
        raise tokens.error("storage type 0 (dense) or 1 (sparse block); CSparse (2) is not supported", storage_pos)
    nbblocks = tokens.integer("nbblocks")
    nrow_blocks = tokens.integer("blocknumber0", low=1)
    ncol_blocks = tokens.integer("blocknumber1", low=1)
    row_edges = _cumulative(tokens, nrow_blocks, "blocksize0", size0)
    col_edges = _cumulative(tokens, ncol_blocks, "blocksize1", size1)
    filled1 = tokens.integer("filled1")
    if filled1 != nrow_blocks + 1:
        raise tokens.error(f"filled1 = blocknumber0 + 1 = {nrow_blocks + 1}", tokens.pos - 1)
    filled2 = tokens.integer("filled2")
    if filled2 != nbblocks:
        raise tokens.error(f"filled2 = nbblocks = {nbblocks}", tokens.pos - 1)
    indptr = [tokens.integer(f"index1_data[{i}]") for i in range(filled1)]
    if indptr[0] != 0 or indptr[-1] != nbblocks or any(b < a for a, b in zip(indptr, indptr[1:])):
        raise tokens.error(f"index1_data to rise from 0 to nbblocks = {nbblocks}, got {indptr}", tokens.pos - 1)
    indices = [tokens.integer(f"index2_data[{k}]") for k in range(filled2)]
    if any(j >= ncol_blocks for j in indices):
        raise tokens.error(f"block-column indices below blocknumber1 = {ncol_blocks}, got {indices}", tokens.pos - 1)
    M = np.zeros((size0, size1))
    for r in range(nrow_blocks):
        r0, r1 = row_edges[r], row_edges[r + 1]
        for k in range(indptr[r], indptr[r + 1]):
            number_pos = tokens.pos
            if tokens.integer(f"the block number {k}") != k:
                raise tokens.error(f"the block number {k}", number_pos)
            c0, c1 = col_edges[indices[k]], col_edges[indices[k] + 1]
            block = tokens.reals((r1 - r0) * (c1 - c0), f"block {k} (column-major)")
            M[r0:r1, c0:c1] = block.reshape(c1 - c0, r1 - r0).T
    return M


def _read_problem(path, extra_vectors: int, max_bytes: int, max_size: int) -> list[np.ndarray]:
    max_bytes = positive_int(max_bytes, "max_bytes")
    max_size = positive_int(max_size, "max_size")
    tokens = _Tokens(Path(path), max_bytes)
    n = tokens.integer("the problem size n", low=1)
    if n > max_size:
        raise tokens.error(f"a problem size n <= max_size = {max_size} (pass a larger max_size to read it)", 0)
    if n > len(tokens.items):
        raise tokens.error(f"a problem size n <= {len(tokens.items)}, the number of tokens in the file "
                           f"(q alone needs n reals)", 0)
    try:
        M = _read_matrix(tokens, n)
        vectors = [tokens.reals(n, name) for name in ("q", "lb", "ub")[: 1 + extra_vectors]]
    except (ValueError, OverflowError, MemoryError) as exc:  # a backstop: the checks above should catch these
        if isinstance(exc, ProblemError):
            raise
        raise ProblemError(f"{path}: malformed Siconos data near token {tokens.pos + 1}: "
                           f"{type(exc).__name__}: {exc}") from None
    return [M, *vectors]


def read_lcp(path, *, max_bytes: int = MAX_FILE_BYTES, max_size: int = MAX_SIZE) -> tuple[np.ndarray, np.ndarray]:
    """``(M, q)`` of a Siconos LCP file (dense or sparse-block ``M``; trailing text ignored).

    Raises ProblemError for a malformed file, one larger than ``max_bytes``, not text, or
    declaring ``n > max_size`` (see the module docstring).
    """
    M, q = _read_problem(path, 0, max_bytes, max_size)
    return M, q


def read_relay(path, *, max_bytes: int = MAX_FILE_BYTES, max_size: int = MAX_SIZE
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(M, q, lb, ub)`` of a Siconos relay file: the LCP format followed by ``lb`` and ``ub``.

    Limits and errors as :func:`read_lcp`.
    """
    M, q, lb, ub = _read_problem(path, 2, max_bytes, max_size)
    if np.any(lb > ub):
        i = int(np.argmax(lb > ub))
        raise ProblemError(f"{path}: lb[{i}] = {lb[i]} exceeds ub[{i}] = {ub[i]}")
    return M, q, lb, ub
