"""A CSR matrix whose products and row selections skip scipy's per-call dispatch (hot loops)."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

try:  # scipy's own kernels: the operator adds ~3-10 us of checks per product
    from scipy.sparse._sparsetools import csr_matvec, csr_matvecs
except ImportError:  # pragma: no cover - a scipy without them uses the operator
    csr_matvec = csr_matvecs = None


class Csr:
    """Immutable CSR data; ``a @ z`` for one vector or a (columns x k) block, ``rows(idx)``.

    The uniformisation loops make thousands of small products; on models of a few hundred
    states scipy's operator overhead is larger than the arithmetic.
    """

    __slots__ = ("data", "indices", "indptr", "shape")

    def __init__(self, mat: sp.csr_matrix | None = None, *, parts=None, shape=None):
        if mat is not None:
            mat = sp.csr_matrix(mat)
            parts, shape = (mat.indptr, mat.indices, mat.data.astype(np.float64)), mat.shape
        self.indptr, self.indices, self.data = parts
        self.shape = (int(shape[0]), int(shape[1]))

    def to_scipy(self) -> sp.csr_matrix:
        return sp.csr_matrix((self.data, self.indices, self.indptr), shape=self.shape)

    def __matmul__(self, z: np.ndarray) -> np.ndarray:
        z = np.ascontiguousarray(z, dtype=np.float64)
        rows, cols = self.shape
        if csr_matvec is None:
            return self.to_scipy() @ z
        if z.ndim == 1:
            out = np.zeros(rows)
            csr_matvec(rows, cols, self.indptr, self.indices, self.data, z, out)
            return out
        out = np.zeros((rows, z.shape[1]))
        csr_matvecs(
            rows, cols, z.shape[1], self.indptr, self.indices, self.data, z.ravel(), out.ravel()
        )
        return out

    def rows(self, idx: np.ndarray) -> Csr:
        """The submatrix of rows ``idx`` (in that order)."""
        start = self.indptr[idx]
        count = self.indptr[idx + 1] - start
        indptr = np.zeros(idx.size + 1, dtype=self.indptr.dtype)
        np.cumsum(count, out=indptr[1:])
        take = np.repeat(start - indptr[:-1], count) + np.arange(int(indptr[-1]))
        return Csr(
            parts=(indptr, self.indices[take], self.data[take]), shape=(idx.size, self.shape[1])
        )

    def transpose(self) -> Csr:
        return Csr(self.to_scipy().T.tocsr())
