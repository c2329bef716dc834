"""A fitted RBF support vector machine as plain arrays, with numpy inference.

scikit-learn's ``SVC`` cannot be stored without pickle, so after fitting we keep only the arrays
that define its decision function (support vectors, dual coefficients, intercepts) and evaluate
it with numpy. :func:`ovr_scores` reproduces ``SVC.decision_function`` with
``decision_function_shape='ovr'`` (one-vs-one votes plus a confidence term bounded in
(-1/3, 1/3)), so ``argmax`` agrees with ``SVC.predict``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from sklearn.svm import SVC

from ikt_ros.errors import ModelError
from ikt_ros.records import F64Array


@dataclass(frozen=True)
class SvmState:
    """Arrays of a fitted multi-class RBF SVM (libsvm's one-vs-one layout).

    ``support_vectors``: ``(n_sv, D)``; ``dual_coef``: ``(n_classes - 1, n_sv)``;
    ``intercept``: ``(n_classes * (n_classes - 1) / 2,)``; ``n_support``: ``(n_classes,)``;
    ``gamma``: RBF width parameter (``exp(-gamma * |x - sv|^2)``).
    """

    support_vectors: F64Array
    dual_coef: F64Array
    intercept: F64Array
    n_support: npt.NDArray[np.int64]
    gamma: float

    @classmethod
    def from_svc(cls, svc: SVC) -> SvmState:
        """Copy the arrays of a fitted ``SVC(kernel='rbf')``."""
        return cls(
            support_vectors=np.asarray(svc.support_vectors_, dtype=np.float64),
            dual_coef=np.asarray(svc.dual_coef_, dtype=np.float64),
            intercept=np.asarray(svc.intercept_, dtype=np.float64),
            n_support=np.asarray(svc.n_support_, dtype=np.int64),
            gamma=float(svc._gamma),
        )

    @property
    def n_classes(self) -> int:
        """Number of classes the SVM separates."""
        return int(self.n_support.shape[0])


def ovo_decision(state: SvmState, X: F64Array) -> F64Array:
    """One-vs-one decision values ``(n, n_pairs)``; pair ``(i, j)`` > 0 votes for class ``i``.

    (For a binary SVC the sign is scikit-learn's: > 0 means the second class.)
    """
    sv = state.support_vectors
    sq = np.einsum("ij,ij->i", X, X)[:, None] + np.einsum("ij,ij->i", sv, sv)[None, :]
    sq -= 2.0 * (X @ sv.T)
    np.maximum(sq, 0.0, out=sq)
    K = np.exp(-state.gamma * sq)  # (n, n_sv)
    starts = np.concatenate([[0], np.cumsum(state.n_support)])
    n_classes = state.n_classes
    out = np.empty((X.shape[0], n_classes * (n_classes - 1) // 2))
    p = 0
    for i in range(n_classes):
        si = slice(starts[i], starts[i + 1])
        for j in range(i + 1, n_classes):
            sj = slice(starts[j], starts[j + 1])
            out[:, p] = (
                K[:, si] @ state.dual_coef[j - 1, si]
                + K[:, sj] @ state.dual_coef[i, sj]
                + state.intercept[p]
            )
            p += 1
    return out


def ovr_scores(state: SvmState, X: npt.ArrayLike) -> F64Array:
    """One-vs-rest scores ``(n, n_classes)`` exactly as ``SVC.decision_function`` computes them."""
    x = np.asarray(X, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != state.support_vectors.shape[1]:
        raise ModelError(
            f"SVM input: expected shape (n, {state.support_vectors.shape[1]}), got {x.shape}"
        )
    n_classes = state.n_classes
    if n_classes < 2:
        return np.zeros((x.shape[0], max(n_classes, 1)))
    dec = ovo_decision(state, x)
    if n_classes == 2:
        # scikit-learn negates the public dual coefficients and intercept of a binary SVC, so
        # there a positive value votes for the second class.
        dec = -dec
    votes = np.zeros((x.shape[0], n_classes))
    confidence = np.zeros((x.shape[0], n_classes))
    p = 0
    for i in range(n_classes):
        for j in range(i + 1, n_classes):
            d = dec[:, p]
            votes[:, i] += d > 0
            votes[:, j] += d <= 0
            confidence[:, i] += d
            confidence[:, j] -= d
            p += 1
    # Bound the confidence so it only breaks ties between vote counts.
    scaled = confidence / (3.0 * (np.abs(confidence) + 1.0))
    return votes + scaled
