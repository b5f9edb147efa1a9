"""A CSR matrix whose products and row selections skip scipy's per-call dispatch (hot loops)."""

from __future__ import annotations

import sys
import types
from types import ModuleType
from typing import Any

import numpy as np
import numpy.typing as npt

_TOOLS = "scipy.sparse._sparsetools"


def _sparsetools() -> ModuleType | None:
    """scipy's compiled CSR kernels without importing scipy.sparse (~0.18 s of CPU start-up
    that a time-bounded query does not need: scipy.sparse pulls in its array-API layer).
    The extension module does not depend on the package; if it is not where scipy keeps
    it, the package import is the fallback, then none (the scipy operator is used)."""
    if _TOOLS in sys.modules:
        return sys.modules[_TOOLS]
    try:
        import importlib.machinery
        import importlib.util

        spec = importlib.util.find_spec("scipy")  # finds the package, does not run it
        if spec is None or not spec.submodule_search_locations:
            raise ImportError("scipy")
        folder = f"{next(iter(spec.submodule_search_locations))}/sparse"
        for suffix in importlib.machinery.EXTENSION_SUFFIXES:
            path = f"{folder}/_sparsetools{suffix}"
            try:
                loader = importlib.machinery.ExtensionFileLoader(_TOOLS, path)
                tools = importlib.util.spec_from_file_location(_TOOLS, path, loader=loader)
                if tools is None:
                    continue
                module = importlib.util.module_from_spec(tools)
                loader.exec_module(module)
                # registered, so a later `import scipy.sparse` reuses this module
                sys.modules[_TOOLS] = module
                return module
            except (ImportError, OSError):
                continue
        raise ImportError(_TOOLS)
    except ImportError:  # pragma: no cover - an unusual scipy layout: the package import
        try:
            import scipy.sparse._sparsetools as fallback

            found: types.ModuleType = fallback
            return found
        except ImportError:
            return None


_tools = _sparsetools()
if _tools is not None:  # scipy's own kernels: the operator adds ~3-10 us of checks per product
    csc_matvec = _tools.csc_matvec
    csr_matvec = _tools.csr_matvec
    csr_matvecs = _tools.csr_matvecs
    csr_row_index = _tools.csr_row_index
else:  # pragma: no cover - a scipy without them uses the operator
    csc_matvec = csr_matvec = csr_matvecs = csr_row_index = None

Floats = npt.NDArray[np.float64]
Index = npt.NDArray[np.signedinteger[Any]]  # scipy's index arrays: int32 or int64

# Up to this many stored entries one multi-vector call beats a product per column (the
# call overhead dominates); beyond, scipy's multi-vector kernel is the slower one.
MULTI_LIMIT = 20_000


class Csr:
    """Immutable CSR data; ``a @ z`` for one vector or a (columns x k) block, ``rows(idx)``.

    The uniformisation loops make thousands of small products; on models of a few hundred
    states scipy's operator overhead is larger than the arithmetic.
    """

    __slots__ = ("data", "indices", "indptr", "shape")

    indptr: Index
    indices: Index
    data: Floats
    shape: tuple[int, int]

    def __init__(
        self,
        mat: Any = None,  # a scipy sparse matrix
        *,
        parts: tuple[Index, Index, Floats] | None = None,
        shape: tuple[int, int] | None = None,
    ) -> None:
        """From a scipy matrix, or from CSR ``parts`` (indptr, indices, data) and ``shape``."""
        if mat is not None:
            import scipy.sparse as sp

            mat = sp.csr_matrix(mat)
            parts, shape = (mat.indptr, mat.indices, mat.data.astype(np.float64)), mat.shape
        if parts is None or shape is None:
            raise TypeError("Csr needs a matrix, or parts and shape")
        self.indptr, self.indices, self.data = parts
        self.shape = (int(shape[0]), int(shape[1]))

    def to_scipy(self) -> Any:
        """The scipy.sparse.csr_matrix of the same arrays (imports scipy.sparse)."""
        import scipy.sparse as sp

        return sp.csr_matrix((self.data, self.indices, self.indptr), shape=self.shape)

    @property
    def nnz(self) -> int:
        return int(self.indptr[-1])

    def row_sums(self) -> Floats:
        """The sum of each row (rows without entries: 0)."""
        sums: Floats = np.bincount(
            np.repeat(np.arange(self.shape[0]), np.diff(self.indptr)),
            weights=self.data,
            minlength=self.shape[0],
        ).astype(np.float64)
        return sums

    def __matmul__(self, z: Floats) -> Floats:
        rows, cols = self.shape
        if csr_matvec is None:
            product: Floats = self.to_scipy() @ z
            return product
        if z.ndim == 1:
            out = np.zeros(rows)
            csr_matvec(rows, cols, self.indptr, self.indices, self.data, _dense(z), out)
            return out
        if self.data.size <= MULTI_LIMIT:
            z = np.ascontiguousarray(z, dtype=np.float64)
            out = np.zeros((rows, z.shape[1]))
            csr_matvecs(
                rows, cols, z.shape[1], self.indptr, self.indices, self.data, z.ravel(), out.ravel()
            )
            return out
        # column by column: scipy's multi-vector kernel is ~1.3x slower than two products
        out = np.zeros((rows, z.shape[1]), order="F")
        for j in range(z.shape[1]):
            csr_matvec(rows, cols, self.indptr, self.indices, self.data, _dense(z[:, j]), out[:, j])
        return out

    def rows(self, idx: npt.NDArray[np.integer[Any]]) -> Csr:
        """The submatrix of rows ``idx`` (in that order)."""
        idx = np.asarray(idx, dtype=self.indptr.dtype)
        start = self.indptr[idx]
        indptr = np.zeros(idx.size + 1, dtype=self.indptr.dtype)
        np.cumsum(self.indptr[idx + 1] - start, out=indptr[1:])
        nnz = int(indptr[-1])
        if csr_row_index is None:
            count = np.diff(indptr)
            take = np.repeat(start - indptr[:-1], count) + np.arange(nnz)
            parts: tuple[Index, Index, Floats] = (indptr, self.indices[take], self.data[take])
        else:
            indices, data = np.empty(nnz, dtype=self.indices.dtype), np.empty(nnz)
            csr_row_index(idx.size, idx, self.indptr, self.indices, self.data, indices, data)
            parts = (indptr, indices, data)
        return Csr(parts=parts, shape=(idx.size, self.shape[1]))

    def rmatvec(self, z: Floats) -> Floats:
        """A^T z: the CSR arrays of A are the CSC arrays of A^T (no transpose is built)."""
        rows, cols = self.shape
        if csc_matvec is None:
            product: Floats = self.to_scipy().T @ z
            return product
        out = np.zeros(cols)
        csc_matvec(cols, rows, self.indptr, self.indices, self.data, _dense(z), out)
        return out


def _dense(z: Floats) -> Floats:
    return z if z.flags.c_contiguous and z.dtype == np.float64 else np.ascontiguousarray(z, float)
