"""Distances, RBF kernels and kNN graphs for :mod:`ikt_ros.projection.kema` (numpy/scipy only).

Everything is vectorised over rows and works in row chunks so that a domain of ``n`` rows needs
``O(chunk_rows * n)`` memory, never an ``n x n`` distance matrix unless the caller asks for one.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp

F64 = npt.NDArray[np.float64]

CHUNK_ROWS = 1024
"""Rows per chunk in :func:`distance_graph` (a chunk holds ``CHUNK_ROWS x n`` float64)."""


def sq_distances(A: F64, B: F64) -> F64:
    """Squared Euclidean distances ``(a, b)`` between the rows of ``A (a, D)`` and ``B (b, D)``.

    Uses ``|x|^2 + |y|^2 - 2 x.y`` (one matrix product) and clips rounding below zero.
    """
    a2 = np.sum(A * A, axis=1)
    b2 = np.sum(B * B, axis=1)
    d2: F64 = a2[:, None] + b2[None, :] - 2.0 * (A @ B.T)
    np.maximum(d2, 0.0, out=d2)
    return d2


def rbf_kernel(A: F64, B: F64, sigma: float) -> F64:
    """RBF kernel ``k(x, y) = exp(-|x - y|^2 / (2 sigma^2))``, shape ``(a, b)``.

    ``sigma`` is in the units of the features (Tuia & Camps-Valls' convention).
    """
    d2 = sq_distances(A, B)
    d2 *= -0.5 / (sigma * sigma)
    return np.exp(d2, out=d2)


def distance_graph(
    X: F64, n_neighbors: int, *, chunk_rows: int = CHUNK_ROWS
) -> tuple[float, sp.csr_matrix]:
    """Mean pairwise distance and the symmetrised binary kNN graph of the rows of ``X (n, D)``.

    The mean is over the ``n (n - 1)`` ordered pairs of distinct rows (as ``pdist``), in the
    units of ``X``. The graph links every row to its ``n_neighbors`` nearest *other* rows
    (Euclidean; ties broken by ``argpartition``), then ``G = max(G, G')``: a ``(n, n)`` CSR
    matrix of 0/1 float64 with an empty diagonal. ``n_neighbors`` must be in ``[1, n - 1]``.
    """
    n = X.shape[0]
    total = 0.0
    cols = np.empty((n, n_neighbors), dtype=np.int64)
    for start in range(0, n, chunk_rows):
        stop = min(start + chunk_rows, n)
        d2 = sq_distances(X[start:stop], X)
        rows = np.arange(stop - start)
        d2[rows, rows + start] = 0.0
        total += float(np.sqrt(d2).sum())
        d2[rows, rows + start] = np.inf
        cols[start:stop] = np.argpartition(d2, n_neighbors - 1, axis=1)[:, :n_neighbors]
    mean_distance = total / (n * (n - 1))
    data = np.ones(n * n_neighbors)
    G = sp.csr_matrix((data, (np.repeat(np.arange(n), n_neighbors), cols.ravel())), shape=(n, n))
    W = G.maximum(G.T).tocsr()
    return mean_distance, W
