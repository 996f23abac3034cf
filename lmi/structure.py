"""Sparsity patterns of the decision variables and their linear parameterizations.

The block structure is imposed by construction: ``vec(E) = P_E @ e`` and
``vec(Y) = P_Y @ y`` with sparse 0/1 (or 1/1 for the symmetric copy) matrices built
with vectorized numpy, so that the cvxpy problem has no per-entry Python loops.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

__all__ = ["block_masks", "symmetric_map", "general_map"]


def block_masks(
    state_sizes: np.ndarray, input_sizes: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Boolean masks of the block-diagonal pattern of E (n x n) and Y (m x n).

    Parameters
    ----------
    state_sizes, input_sizes : ndarray of int
        Number of states and of inputs of each subsystem (same length).

    Returns
    -------
    mask_e : ndarray of bool, shape (n, n)
    mask_y : ndarray of bool, shape (m, n)
    """
    sid = np.repeat(np.arange(len(state_sizes)), state_sizes)
    iid = np.repeat(np.arange(len(input_sizes)), input_sizes)
    return sid[:, None] == sid[None, :], iid[:, None] == sid[None, :]


def symmetric_map(mask: np.ndarray) -> sp.csc_matrix:
    """Sparse map from the free lower-triangular entries to vec(E) (column-major).

    Parameters
    ----------
    mask : ndarray of bool, shape (n, n)
        Symmetric pattern of the allowed nonzeros.

    Returns
    -------
    scipy.sparse.csc_matrix, shape (n * n, k)
        ``k`` is the number of free entries of the lower triangle (diagonal included).
    """
    n = mask.shape[0]
    rows, cols = np.nonzero(np.tril(mask))
    k = rows.size
    idx = np.arange(k)
    lower = cols * n + rows  # column-major position of (rows, cols)
    upper = rows * n + cols
    off = rows != cols
    data_rows = np.concatenate([lower, upper[off]])
    data_cols = np.concatenate([idx, idx[off]])
    vals = np.ones(data_rows.size)
    return sp.csc_matrix((vals, (data_rows, data_cols)), shape=(n * n, k))


def general_map(mask: np.ndarray) -> sp.csc_matrix:
    """Sparse map from the free entries of an (m, n) pattern to vec(Y) (column-major).

    Parameters
    ----------
    mask : ndarray of bool, shape (m, n)

    Returns
    -------
    scipy.sparse.csc_matrix, shape (m * n, k)
    """
    m = mask.shape[0]
    cols, rows = np.nonzero(mask.T)  # column-major enumeration
    k = rows.size
    return sp.csc_matrix(
        (np.ones(k), (cols * m + rows, np.arange(k))), shape=(mask.size, k)
    )
