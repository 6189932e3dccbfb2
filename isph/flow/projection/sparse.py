"""Sparse products of the projection's assembly, in numba.

K = (1 - theta) C V_F^-1 C^T + theta S and C = R^T C0 are sparse-times-sparse
products (Gustavson 1978, ACM TOMS 4:250: one dense accumulator row, a list of
the columns touched).  scipy forms them as a chain (a scaled copy, a
transpose, a symbolic pass and a numeric pass per product, a sum, a sort);
here one pass per product writes the CSR arrays directly, the diagonal
scaling and the added S fused in (K's indices sorted, as the preconditioners and
the backends want them).  The result equals scipy's to round-off
(the order of the sums differs).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numba import njit

from ...neighbours import bin_offsets

__all__ = [
    "from_entries",
    "gram_product",
    "row_components",
    "scatter_row",
    "transpose",
    "two_level_components",
    "weighted_product",
]


def transpose(A: sp.csr_matrix) -> sp.csr_matrix:
    """A^T in CSR with sorted column indices (a counting sort of A's entries)."""
    A = sp.csr_matrix(A)
    ptr, idx, val = _transpose(A.indptr, A.indices, A.data, A.shape[1])
    return sp.csr_matrix((val, idx, ptr), shape=(A.shape[1], A.shape[0]))


@njit(cache=True)
def _transpose(indptr, indices, data, ncols):
    nnz = indptr[-1]
    ptr = bin_offsets(indices[:nnz], ncols)
    fill = ptr[:-1].copy()
    out_idx = np.empty(nnz, dtype=np.int32)
    out_val = np.empty(nnz)
    for i in range(indptr.shape[0] - 1):  # rows in order: each column comes out sorted
        for k in range(indptr[i], indptr[i + 1]):
            c = indices[k]
            out_idx[fill[c]] = i
            out_val[fill[c]] = data[k]
            fill[c] += 1
    return ptr, out_idx, out_val


def from_entries(
    rows: np.ndarray, cols: np.ndarray, vals: np.ndarray, shape: tuple[int, int]
) -> sp.csr_matrix:
    """The CSR matrix of the entries (rows[k], cols[k], vals[k]), each (row, column)
    at most once (a fit's weights), columns sorted in every row: scipy's COO
    conversion without its sort and duplicate pass.  Two counting sorts: by column
    (the entries of A^T, rows in input order), then the transpose of that."""
    ptr, idx, val = _by_column(np.asarray(rows, np.int64), np.asarray(cols, np.int64),
                               np.asarray(vals, np.float64), int(shape[1]))  # fmt: skip
    out_ptr, out_idx, out_val = _transpose(ptr, idx, val, int(shape[0]))
    return sp.csr_matrix((out_val, out_idx, out_ptr), shape=shape)


@njit(cache=True)
def _by_column(rows, cols, vals, ncols):
    ptr = bin_offsets(cols, ncols)
    fill = ptr[:-1].copy()
    idx = np.empty(rows.size, dtype=np.int32)
    val = np.empty(rows.size)
    for k in range(rows.size):
        c = cols[k]
        idx[fill[c]] = rows[k]
        val[fill[c]] = vals[k]
        fill[c] += 1
    return ptr, idx, val


def weighted_product(
    A: sp.csr_matrix, B: sp.csr_matrix, weights: np.ndarray | None = None, *, ordered: bool = False
) -> sp.csr_matrix:
    """A diag(weights) B in CSR (weights default 1), its indices sorted if `ordered`."""
    A, B = sp.csr_matrix(A), sp.csr_matrix(B)
    w = np.ones(A.shape[1]) if weights is None else np.ascontiguousarray(weights, float)
    empty = (np.zeros(A.shape[0] + 1, np.int64), np.zeros(0, np.int32), np.zeros(0))
    ptr, idx, val = _product(
        A.indptr, A.indices, A.data, w, B.indptr, B.indices, B.data, B.shape[1], 1.0,
        *empty, 0.0, ordered, False,
    )  # fmt: skip
    return sp.csr_matrix((val, idx, ptr), shape=(A.shape[0], B.shape[1]))


def gram_product(
    C: sp.csr_matrix, weights: np.ndarray, scale: float = 1.0,
    S: sp.csr_matrix | None = None, s_scale: float = 0.0,
) -> sp.csr_matrix:  # fmt: skip
    """scale C diag(weights) C^T + s_scale S (S symmetric) in CSR with sorted indices.

    The product is symmetric, so only its upper triangle is formed (half the
    work of the general product: a cursor per row of C^T skips the columns left
    of the diagonal) and the lower one is its transpose; row i of the result is
    the lower part's row i followed by the upper part's, already in order.
    """
    C = sp.csr_matrix(C)
    Ct = transpose(C)
    n = C.shape[0]
    if S is None:
        S, s_scale = sp.csr_matrix((n, n)), 0.0
    S = sp.csr_matrix(S)
    S.sort_indices()
    u_ptr, u_idx, u_val = _product(
        C.indptr, C.indices, C.data, np.ascontiguousarray(weights, float),
        Ct.indptr, Ct.indices, Ct.data, n, float(scale),
        S.indptr, S.indices, S.data, float(s_scale), True, True,
    )  # fmt: skip
    l_ptr, l_idx, l_val = _transpose(u_ptr, u_idx, u_val, n)  # lower part, diagonal included
    ptr, idx, val = _symmetric_rows(u_ptr, u_idx, u_val, l_ptr, l_idx, l_val)
    return sp.csr_matrix((val, idx, ptr), shape=(n, n))


@njit(cache=True)
def _symmetric_rows(u_ptr, u_idx, u_val, l_ptr, l_idx, l_val):
    """Rows of L + U - diag: the strictly lower entries of L's row (columns < i, in
    order), then U's row (columns >= i, diagonal first)."""
    n = u_ptr.shape[0] - 1
    ptr = np.zeros(n + 1, dtype=np.int64)
    for i in range(n):
        ptr[i + 1] = ptr[i] + (u_ptr[i + 1] - u_ptr[i]) + (l_ptr[i + 1] - l_ptr[i])
        if l_ptr[i + 1] > l_ptr[i] and l_idx[l_ptr[i + 1] - 1] == i:
            ptr[i + 1] -= 1  # the diagonal, stored in both
    idx = np.empty(ptr[n], dtype=np.int32)
    val = np.empty(ptr[n])
    for i in range(n):
        k = ptr[i]
        for p in range(l_ptr[i], l_ptr[i + 1]):
            if l_idx[p] < i:
                idx[k] = l_idx[p]
                val[k] = l_val[p]
                k += 1
        for p in range(u_ptr[i], u_ptr[i + 1]):
            idx[k] = u_idx[p]
            val[k] = u_val[p]
            k += 1
    return ptr, idx, val


@njit(cache=True, inline="always")
def scatter_row(i, k, v, ptr, idx, val, first, upper, mark, cols, acc, c):
    """acc += v * (row k of a CSR matrix) for output row i, recording new columns in
    `cols` (c of them so far; returns the new count).  With `upper` the columns < i
    are skipped, `first[k]` remembering where row k's columns >= i begin."""
    if upper:
        while first[k] < ptr[k + 1] and idx[first[k]] < i:
            first[k] += 1
    for q in range(np.uint64(first[k]), np.uint64(ptr[k + 1])):  # unsigned: no wrap test
        j = np.uint64(idx[q])
        if mark[j] != i:
            mark[j] = i
            cols[c] = j
            c += 1
            acc[j] = v * val[q]
        else:
            acc[j] += v * val[q]
    return c


@njit(cache=True)
def _product(a_ptr, a_idx, a_val, w, b_ptr, b_idx, b_val, ncols, scale,
             s_ptr, s_idx, s_val, s_scale, ordered, upper):  # fmt: skip
    """scale A diag(w) B + s_scale S (S on the same shape, possibly empty) in CSR,
    each row's columns sorted if `ordered`; with `upper` only the columns j >= i
    (the rows of B and S sorted).

    One pass over the rows with a marker array, one accumulator row and an output
    buffer that doubles when full.  With `upper` the rows are visited in ascending
    i, so the first column >= i of every row of B (and S) only moves right: a
    cursor per row keeps it, and the columns left of it are never read.
    """
    n = a_ptr.shape[0] - 1
    b_first = b_ptr[:-1].copy()
    s_first = s_ptr[:-1].copy()
    size = max(16, 2 * (a_idx.shape[0] + s_idx.shape[0]))
    out_idx = np.empty(size, dtype=np.int32)
    out_val = np.empty(size)
    ptr = np.zeros(n + 1, dtype=np.int64)
    mark = np.full(ncols, -1, dtype=np.int64)
    acc = np.empty(ncols)
    cols = np.empty(ncols, dtype=np.int32)
    nz = 0
    for i in range(n):
        c = 0
        for ka in range(a_ptr[i], a_ptr[i + 1]):
            k = a_idx[ka]
            c = scatter_row(i, k, scale * a_val[ka] * w[k], b_ptr, b_idx, b_val, b_first,
                             upper, mark, cols, acc, c)  # fmt: skip
        if s_scale != 0.0:
            c = scatter_row(i, i, s_scale, s_ptr, s_idx, s_val, s_first, upper, mark, cols,
                             acc, c)  # fmt: skip
        if nz + c > size:
            size = max(2 * size, nz + c)
            grown_idx = np.empty(size, dtype=np.int32)
            grown_idx[:nz] = out_idx[:nz]
            grown_val = np.empty(size)
            grown_val[:nz] = out_val[:nz]
            out_idx, out_val = grown_idx, grown_val
        row = cols[:c]
        if ordered:
            row.sort()
        for t in range(c):
            out_idx[nz + t] = row[t]
            out_val[nz + t] = acc[row[t]]
        nz += c
        ptr[i + 1] = nz
    return ptr, out_idx[:nz].copy(), out_val[:nz].copy()


def row_components(indptr, indices, ncols: int, *, square: bool = False) -> np.ndarray:
    """Component labels (0, 1, ... in order of first row) of the rows of a CSR matrix A,
    two rows joined when they share a column: the components of the graph of A A^T.

    `square`: A is square with a symmetric pattern and row i is also joined to column
    i (its diagonal, stored or not): then these are the components of A's own graph.
    One union-find pass over A's entries (numba).
    """
    return _row_components(indptr, indices, ncols, square)


def two_level_components(R: sp.csr_matrix, C0: sp.csr_matrix) -> np.ndarray:
    """:func:`row_components` of C = R^T C0 (R: (m, n), C0: (m, ncols), both CSR)
    without forming C: column i of R joins the rows k of C0 it touches, and each
    such row its columns (a row of C0 that R does not reach is not in C).  Entries
    are structural: a stored zero still joins."""
    return _two_level_components(R.indptr, R.indices, C0.indptr, C0.indices, R.shape[1],
                                 C0.shape[1])  # fmt: skip


@njit(cache=True)
def _two_level_components(r_ptr, r_idx, c_ptr, c_idx, n, ncols):
    m = r_ptr.size - 1
    parent = np.arange(n + m + ncols)
    for k in range(m):
        if r_ptr[k + 1] == r_ptr[k]:
            continue
        for p in range(r_ptr[k], r_ptr[k + 1]):
            _union(parent, r_idx[p], n + k)
        for p in range(c_ptr[k], c_ptr[k + 1]):
            _union(parent, n + k, n + m + c_idx[p])
    return _labels(parent, n)


@njit(cache=True)
def _find(parent, i):
    root = i
    while parent[root] != root:
        root = parent[root]
    while parent[i] != root:  # path compression
        parent[i], i = root, parent[i]
    return root


@njit(cache=True)
def _union(parent, a, b):
    ra, rb = _find(parent, a), _find(parent, b)
    if ra < rb:
        parent[rb] = ra
    elif rb < ra:
        parent[ra] = rb


@njit(cache=True)
def _row_components(indptr, indices, ncols, square):
    n = indptr.size - 1
    parent = np.arange(n + ncols)
    for i in range(n):
        if square:
            _union(parent, i, n + i)
        for k in range(indptr[i], indptr[i + 1]):
            _union(parent, i, n + indices[k])
    return _labels(parent, n)


@njit(cache=True)
def _labels(parent, n):
    """Labels 0, 1, ... (in order of first node) of the roots of nodes 0 .. n - 1."""
    labels = np.empty(n, dtype=np.int64)
    root_label = np.full(parent.size, -1, dtype=np.int64)
    count = 0
    for i in range(n):
        r = _find(parent, i)
        if root_label[r] < 0:
            root_label[r] = count
            count += 1
        labels[i] = root_label[r]
    return labels
