"""The generalised eigenproblem of :mod:`ikt_ros.projection.kema`, in kernel-factor coordinates.

With ``K = Phi Phi'`` (``Phi = blockdiag(Phi_d)``, ``n x r``), KEMA's pencil
``K A K alpha = lambda K B K alpha`` becomes ``P w = lambda Q w`` with ``P = Phi' A Phi`` and
``Q = Phi' B Phi`` (``r x r``). :func:`pencil` builds ``P`` and ``Q`` without any ``n x n``
matrix; :func:`solve_pencil` solves it by range reduction and whitening (numpy/scipy only).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
import scipy.linalg as la
import scipy.sparse as sp

from ikt_ros.errors import ModelError

F64 = npt.NDArray[np.float64]


def pencil(
    phis: Sequence[F64],
    codes: Sequence[npt.NDArray[np.int64]],
    graphs: Sequence[sp.csr_matrix],
    mu: float,
) -> tuple[F64, F64]:
    """``P = Phi' A Phi`` and ``Q = Phi' B Phi`` (``r x r``), ``Phi = blockdiag(Phi_d)``.

    ``codes[d]``: ``(n_d,)`` class index of each row, -1 if unlabeled. ``Ls`` and ``Ld`` enter
    through per-class sums ``G_c = Phi' 1_c``, because ``Ws = s_s sum_c 1_c 1_c'`` and
    ``Wd = s_d (1_lab 1_lab' - sum_c 1_c 1_c')``.
    """
    n_classes = 1 + max(int(c.max()) for c in codes)
    count = np.zeros(n_classes, dtype=np.int64)  # rows per class, all domains together
    for c in codes:
        count += np.bincount(c[c >= 0], minlength=n_classes)
    n_lab = int(count.sum())
    same = float(np.sum(count.astype(np.float64) ** 2))  # sum(Ws) before rescaling
    w_total = float(sum(W.sum() for W in graphs))  # sum(W)
    s_s = w_total / same  # Ws rescaled to the total weight of W
    s_d = w_total / (float(n_lab) ** 2 - same)  # Wd rescaled to the total weight of W
    sizes = [phi.shape[1] for phi in phis]
    offsets = np.concatenate([[0], np.cumsum(sizes)])
    r = int(offsets[-1])
    P = np.zeros((r, r))
    Q = np.zeros((r, r))
    G_blocks = []
    for d, (phi, c, W) in enumerate(zip(phis, codes, graphs, strict=True)):
        lab = c >= 0
        block = slice(offsets[d], offsets[d + 1])
        degree = np.asarray(W.sum(axis=1)).ravel()
        L_phi = degree[:, None] * phi - W @ phi  # L_d Phi_d, L_d = D_d - G_d
        ds = np.where(lab, s_s * count[np.maximum(c, 0)], 0.0)  # degrees of Ws
        dd = np.where(lab, s_d * (n_lab - count[np.maximum(c, 0)]), 0.0)  # degrees of Wd
        P[block, block] = phi.T @ ((1.0 - mu) * L_phi + mu * ds[:, None] * phi)
        Q[block, block] = phi.T @ (dd[:, None] * phi)
        onehot = sp.csr_matrix(
            (np.ones(int(lab.sum())), (c[lab], np.flatnonzero(lab))),
            shape=(n_classes, phi.shape[0]),
        )
        G_blocks.append(np.asarray(onehot @ phi))  # G_c = Phi_d' 1_c, (n_classes, r_d)
    G = np.hstack(G_blocks)  # (n_classes, r)
    g = G.sum(axis=0)  # Phi' 1_lab
    GG = G.T @ G
    P -= mu * s_s * GG  # Phi' Ls Phi = Phi' Ds Phi - s_s sum_c G_c G_c'
    Q -= s_d * (np.outer(g, g) - GG)  # Phi' Ld Phi = Phi' Dd Phi - s_d (g g' - sum_c G_c G_c')
    return 0.5 * (P + P.T), 0.5 * (Q + Q.T)


def solve_pencil(P: F64, Q: F64, max_components: int, tol: float) -> tuple[F64, F64]:
    """Smallest eigenpairs of ``P w = lambda Q w`` with ``w' Q w = 1``.

    The method is step 2-3 of :mod:`ikt_ros.projection.kema`'s docstring.

    Returns ``(lambda (c,), w (r, c))`` with ``c = min(max_components, rank P, rank Q)``.
    """
    s, U_all = la.eigh(Q)
    keep = s > tol * max(float(s[-1]), 0.0)
    if not np.any(keep):
        raise ModelError("KEMA: K B K is zero; the labels do not separate any rows")
    U, V, s = U_all[:, keep], U_all[:, ~keep], s[keep]
    p_eig = la.eigvalsh(P)
    p_max = max(float(p_eig[-1]), 0.0)
    rank_P = int(np.sum(p_eig > tol * p_max)) if p_max > 0.0 else 0
    n_comp = min(max_components, rank_P, int(s.shape[0]))
    if n_comp < 1:
        raise ModelError("KEMA: K A K is zero; nothing to align")
    P_UU = U.T @ P @ U
    if V.shape[1]:
        P_UV = U.T @ P @ V
        t, T = la.eigh(V.T @ P @ V)
        good = t > tol * p_max
        pinv_VV = (T[:, good] / t[good]) @ T[:, good].T  # truncated P_VV^+
        schur = P_UU - P_UV @ pinv_VV @ P_UV.T
    else:
        schur = P_UU
    white = 1.0 / np.sqrt(s)
    M = white[:, None] * schur * white[None, :]  # S^(-1/2) (Schur complement) S^(-1/2)
    lam, beta = la.eigh(0.5 * (M + M.T), subset_by_index=[0, n_comp - 1])
    a = white[:, None] * beta
    w = U @ a
    if V.shape[1]:
        w -= V @ (pinv_VV @ (P_UV.T @ a))
    return lam, w


def truncated_eigh(K: F64, tol: float) -> tuple[F64, F64]:
    """Eigenvalues above ``tol * max`` (ascending) and their eigenvectors of symmetric ``K``."""
    lam, V = la.eigh(K)
    keep = lam > tol * float(lam[-1])
    return lam[keep], V[:, keep]
