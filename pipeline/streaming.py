"""Statistics over many realizations in bounded memory.

The ensemble stage sees its realizations one at a time. What it keeps is independent of
their number ``N``:

- :class:`Moments`: per-element count, mean and sum of squared deviations ``M2`` (float64),
  updated one realization at a time by Welford's recurrence (Welford 1962; Chan, Golub and
  LeVeque 1983 for combining two partial results, :meth:`Moments.merge`), NaN-aware: a NaN
  leaves that element's accumulators unchanged. Its mean and sample variance equal the
  two-pass ``numpy.nanmean`` / ``numpy.nanvar(ddof=1)`` to rounding (relative difference of
  order ``N`` times the machine epsilon at worst; 1e-12 for the sizes used here).
- :class:`RowSpill`: rows of one length (one per realization) appended to an unnamed temporary
  file, read back either row by row (a replay in realization order) or as a block of columns
  for all rows (a spatial chunk). Only the block in hand is in memory. The file is laid out
  in column tiles of the chunk width (:func:`tile_width_for`) so that a chunk is one
  contiguous read whether or not the spill fits the page cache.
- :func:`chunked_nan_quantile`: exact quantiles over the rows, equal to ``numpy.nanquantile``
  ('linear') bit for bit, computed a chunk of columns at a time; the chunk width is chosen so
  that the chunk and its sorted copy fit ``budget_bytes``.
- :func:`chunked_gram`: rows of the Gram matrix ``A A^T`` of the spilled rows over a column
  range, accumulated over column chunks of the same bounded size; :func:`row_blocks` splits the
  rows so that each block of the ``N x N`` result fits a budget too.

Memory in use is then the per-element accumulators (a few copies of one realization), the
chunk budget, and any ``O(N)`` per-realization scalars the caller keeps; disk holds the spill
(``N`` times a realization's values, float64), removed when the spill is closed.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: Default bytes for one chunk of an exact chunked pass (quantiles, Gram matrix).
DEFAULT_BUDGET_BYTES = 8 * 2**20


class Moments:
    """Per-element count, mean and M2 over a stream of arrays of one shape, ignoring NaN.

    Parameters
    ----------
    shape : tuple of int
        Shape of every array added.
    """

    def __init__(self, shape: tuple[int, ...]) -> None:
        self.count = np.zeros(shape, np.int64)
        self.mean = np.zeros(shape)
        self.m2 = np.zeros(shape)

    def add(self, values: FloatArray) -> None:
        """Add one array (one realization); NaN elements are not counted.

        Parameters
        ----------
        values : ndarray
            Of the accumulator's shape.
        """
        x = np.asarray(values, float)
        if x.shape != self.mean.shape:
            raise ValueError(f"array of shape {x.shape} added to moments of shape {self.mean.shape}")
        ok = np.isfinite(x)
        self.count += ok
        delta = np.where(ok, x - self.mean, 0.0)
        self.mean += delta / np.maximum(self.count, 1)
        self.m2 += delta * np.where(ok, x - self.mean, 0.0)

    def merge(self, other: Moments) -> None:
        """Combine with the moments of another, disjoint set of arrays (Chan et al. 1983).

        Parameters
        ----------
        other : Moments
            Of the same shape.
        """
        n_a, n_b = self.count, other.count
        n = n_a + n_b
        delta = other.mean - self.mean
        with np.errstate(invalid="ignore", divide="ignore"):
            frac = np.where(n > 0, n_b / np.maximum(n, 1), 0.0)
        self.mean = self.mean + delta * frac
        self.m2 = self.m2 + other.m2 + delta**2 * n_a * frac
        self.count = n

    def mean_or_nan(self) -> FloatArray:
        """Mean; NaN where no value was counted."""
        return np.where(self.count >= 1, self.mean, np.nan)

    def std(self, ddof: int = 1) -> FloatArray:
        """Standard deviation with ``ddof``; NaN where fewer than ``ddof + 1`` values."""
        with np.errstate(invalid="ignore", divide="ignore"):
            var = self.m2 / (self.count - ddof)
        return np.where(self.count > ddof, np.sqrt(np.maximum(var, 0.0)), np.nan)

    def sem(self) -> FloatArray:
        """Standard error of the mean, ``std(ddof=1) / sqrt(count)``; NaN below two values."""
        return self.std(1) / np.sqrt(np.maximum(self.count, 1))


class RowSpill:
    """Float64 rows of one length appended to an unnamed temporary file, stored in column tiles.

    The file holds the rows tile by tile: tile ``t`` is columns ``t W : (t + 1) W`` of every row
    (``W`` = ``tile_width``), its rows one after the other. A block of columns of all rows,
    what the chunked passes read, is then one contiguous read per tile instead of one small
    read per row: with a spill larger than the page cache, ``N`` reads of a few kB each at
    scattered offsets made the gather-correlation pass of a thousand realizations disk-bound.
    With one tile (the default) the layout is plain row-major.

    Parameters
    ----------
    row_size : int
        Values per row.
    directory : str or Path, optional
        Where the temporary file lives (default: the system's temporary folder, ``TMPDIR``).
        The file has no name and is removed when the spill is closed or the process ends.
    capacity : int, optional
        Most rows the spill will hold; required with more than one tile (it fixes where each
        tile starts).
    tile_width : int, optional
        Columns per tile (default: ``row_size``, one tile); see :func:`tile_width_for`.
    """

    def __init__(
        self,
        row_size: int,
        directory: str | Path | None = None,
        capacity: int | None = None,
        tile_width: int | None = None,
    ) -> None:
        self.row_size = int(row_size)
        self.tile_width = self.row_size if tile_width is None else max(1, min(int(tile_width), self.row_size))
        if self.tile_width < self.row_size and (capacity is None or capacity < 1):
            raise ValueError("a spill of several column tiles needs its capacity (rows) in advance")
        self.capacity = None if capacity is None else int(capacity)
        self.rows = 0
        self._file = tempfile.TemporaryFile(dir=directory)

    def __enter__(self) -> RowSpill:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Remove the file."""
        self._file.close()

    @property
    def nbytes(self) -> int:
        """Bytes of the rows held."""
        return self.rows * self.row_size * 8

    def tiles(self, start: int = 0, stop: int | None = None) -> Iterator[tuple[int, int]]:
        """The tiles' column ranges ``(c0, c1)`` that overlap columns ``start:stop``."""
        stop = self.row_size if stop is None else stop
        w = self.tile_width
        for c0 in range((start // w) * w, stop, w):
            yield c0, min(c0 + w, self.row_size)

    def _offset(self, c0: int, row: int, column: int) -> int:
        """Byte offset of ``(row, column)`` in the tile starting at column ``c0``."""
        rows_per_tile = self.capacity if self.tile_width < self.row_size else 0  # one tile: no bound
        width = min(self.tile_width, self.row_size - c0)
        return 8 * (c0 * rows_per_tile + row * width + (column - c0))

    def append(self, row: FloatArray) -> None:
        """Append one row (any shape with ``row_size`` values, written in C order)."""
        flat = np.ascontiguousarray(row, dtype=np.float64).reshape(-1)
        if flat.size != self.row_size:
            raise ValueError(f"row of {flat.size} values appended to a spill of rows of {self.row_size}")
        if self.capacity is not None and self.rows >= self.capacity:
            raise ValueError(f"spill of capacity {self.capacity} rows is full")
        fd = self._file.fileno()
        for c0, c1 in self.tiles():
            os.pwrite(fd, memoryview(flat[c0:c1]).cast("B"), self._offset(c0, self.rows, c0))
        self.rows += 1

    def iter_rows(self, budget_bytes: int = DEFAULT_BUDGET_BYTES) -> Iterator[FloatArray]:
        """The rows in the order they were appended, read a block of rows within ``budget_bytes`` at a time."""
        for r0, r1 in row_blocks(self.rows, self.row_size * 8, budget_bytes):
            yield from self.columns(0, self.row_size, rows=(r0, r1))

    def columns(self, start: int, stop: int, rows: tuple[int, int] | None = None) -> FloatArray:
        """Columns ``start:stop`` of every row (or of ``rows[0]:rows[1]``), shape (rows, stop - start).

        A range that covers whole tiles is read with one read per tile; part of a tile, with
        one read per row.
        """
        r0, r1 = rows if rows is not None else (0, self.rows)
        out = np.empty((r1 - r0, stop - start))
        fd = self._file.fileno()
        for c0, c1 in self.tiles(start, stop):
            a, b = max(start, c0), min(stop, c1)
            if a == c0 and b == c1 and (b - a == stop - start):  # the whole request is this tile
                _read_exactly(fd, out, self._offset(c0, r0, a))
                continue
            if a == c0 and b == c1:  # whole tile, rows contiguous in the file
                block = np.empty((r1 - r0, b - a))
                _read_exactly(fd, block, self._offset(c0, r0, a))
                out[:, a - start : b - start] = block
                continue
            for j, i in enumerate(range(r0, r1)):
                _read_exactly(fd, out[j, a - start : b - start], self._offset(c0, i, a))
        return out


def _read_exactly(fd: int, out: FloatArray, offset: int) -> None:
    """Fill the C-contiguous array ``out`` from the file at ``offset``, or raise OSError."""
    buf = memoryview(out).cast("B")
    done = 0
    while done < buf.nbytes:
        got = os.preadv(fd, [buf[done:]], offset + done)
        if got <= 0:
            raise OSError(f"spill file: read {done} of {buf.nbytes} bytes at offset {offset}")
        done += got


def tile_width_for(capacity: int, budget_bytes: int, copies: int = 2) -> int:
    """Tile width of a spill of ``capacity`` rows whose tile, ``copies`` times, fits ``budget_bytes``.

    The chunked passes then read one tile per chunk: :func:`chunked_nan_quantile` holds a
    chunk and its sorted copy (``copies=2``), :func:`chunked_gram` one chunk (``copies=1``,
    within the share of the budget its caller gives it).
    """
    return max(1, int(budget_bytes) // (8 * max(int(capacity), 1) * copies))


def spill_chunks(spill: RowSpill, start: int, stop: int, budget_bytes: int, copies: int) -> Iterator[tuple[int, int]]:
    """Column ranges covering ``start:stop``, each within one tile of ``spill`` and within the budget.

    :func:`column_chunks` cut at the tile boundaries, so that each range is read from one tile.
    """
    for c0, c1 in spill.tiles(start, stop):
        yield from column_chunks(spill.rows, max(start, c0), min(stop, c1), budget_bytes, copies)


def column_chunks(n_rows: int, start: int, stop: int, budget_bytes: int, copies: int = 2) -> Iterator[tuple[int, int]]:
    """Column ranges covering ``start:stop`` whose ``n_rows x width`` float64 block, times ``copies``, fits the budget.

    Parameters
    ----------
    n_rows : int
        Rows of a block.
    start, stop : int
        Column range to cover.
    budget_bytes : int
        Bytes allowed for ``copies`` blocks; at least one column per chunk whatever the budget.
    copies : int
        Blocks of that size alive at once (a block and its sorted copy: 2).

    Yields
    ------
    tuple of int
        ``(c0, c1)``.
    """
    width = max(1, int(budget_bytes) // (8 * max(n_rows, 1) * copies))
    for c0 in range(start, stop, width):
        yield c0, min(c0 + width, stop)


def nan_quantile(a: FloatArray, q: Sequence[float]) -> FloatArray:
    """Quantiles over axis 0 ignoring NaN, vectorised (``numpy.nanquantile``, linear method).

    Parameters
    ----------
    a : ndarray, shape (n, ...)
        Values, NaN where missing.
    q : sequence of float
        Quantile levels in [0, 1].

    Returns
    -------
    ndarray, shape (len(q), ...)
        NaN where a column has no finite value; equal to ``numpy.nanquantile`` bit for bit.
    """
    a = np.asarray(a, float)
    s = np.sort(a, axis=0)  # NaN sort to the end
    n = np.isfinite(a).sum(axis=0)
    out = np.full((len(q), *a.shape[1:]), np.nan)
    for i, level in enumerate(q):
        pos = level * np.maximum(n - 1, 0)
        lo = np.floor(pos).astype(np.int64)
        hi = np.minimum(lo + 1, np.maximum(n - 1, 0))
        frac = pos - lo
        v_lo = np.take_along_axis(s, lo[None], axis=0)[0]
        v_hi = np.take_along_axis(s, hi[None], axis=0)[0]
        # numpy's _lerp form, so that results match numpy.nanquantile to the last bit
        val = v_lo + (v_hi - v_lo) * frac
        val = np.where(frac >= 0.5, v_hi - (v_hi - v_lo) * (1 - frac), val)
        out[i] = np.where(n > 0, val, np.nan)
    return out


def chunked_nan_quantile(spill: RowSpill, q: Sequence[float], budget_bytes: int = DEFAULT_BUDGET_BYTES) -> FloatArray:
    """Exact NaN-ignoring quantiles over the rows of a spill, a chunk of columns at a time.

    Parameters
    ----------
    spill : RowSpill
        One row per realization.
    q : sequence of float
        Quantile levels in [0, 1].
    budget_bytes : int
        Bytes for a chunk and its sorted copy.

    Returns
    -------
    ndarray, shape (len(q), row_size)
        Equal to ``numpy.nanquantile(rows, q, axis=0)`` bit for bit, whatever the budget.
    """
    out = np.full((len(q), spill.row_size), np.nan)
    for c0, c1 in spill_chunks(spill, 0, spill.row_size, budget_bytes, copies=2):
        out[:, c0:c1] = nan_quantile(spill.columns(c0, c1), q)
    return out


def row_blocks(n_rows: int, row_bytes: int, budget_bytes: int) -> Iterator[tuple[int, int]]:
    """Row ranges covering ``0:n_rows`` whose rows of ``row_bytes`` bytes each fit ``budget_bytes``.

    Parameters
    ----------
    n_rows : int
        Rows to cover.
    row_bytes : int
        Bytes of one row of a block.
    budget_bytes : int
        Bytes allowed for one block; at least one row per block whatever the budget.

    Yields
    ------
    tuple of int
        ``(r0, r1)``.
    """
    height = max(1, int(budget_bytes) // max(int(row_bytes), 1))
    for r0 in range(0, n_rows, height):
        yield r0, min(r0 + height, n_rows)


def chunked_gram(
    spill: RowSpill,
    start: int,
    stop: int,
    budget_bytes: int = DEFAULT_BUDGET_BYTES,
    rows: tuple[int, int] | None = None,
) -> FloatArray:
    """Rows of ``A A^T`` of the spilled rows ``A`` restricted to columns ``start:stop``, by column chunks.

    Parameters
    ----------
    spill : RowSpill
        One row per realization.
    start, stop : int
        Column range of the dot products.
    budget_bytes : int
        Bytes for one chunk of columns of all rows (the only array besides the result).
    rows : tuple of int, optional
        ``(r0, r1)``: only the dot products of rows ``r0:r1`` with every row (default: all rows).

    Returns
    -------
    ndarray, shape (r1 - r0, rows)
        Dot products of rows ``r0:r1`` with every row (NaN propagates as in a plain product).
    """
    from scipy.linalg.blas import dgemm

    r0, r1 = rows if rows is not None else (0, spill.rows)
    gram = np.zeros((r1 - r0, spill.rows))
    for c0, c1 in spill_chunks(spill, start, stop, budget_bytes, copies=1):
        block = spill.columns(c0, c1)
        # gram += block[r0:r1] @ block.T in place, without a temporary product or copies:
        # a C-ordered (rows, width) array is the Fortran-ordered transpose BLAS takes as is
        dgemm(1.0, block.T, block[r0:r1].T, beta=1.0, c=gram.T, trans_a=True, overwrite_c=True)
    return gram
