"""A fitted RBF support vector machine as plain arrays, with numpy inference.

scikit-learn's ``SVC`` cannot be stored without pickle, so after fitting we keep only the arrays
that define its decision function (support vectors, dual coefficients, intercepts) and evaluate
it with numpy. :func:`ovr_scores` reproduces ``SVC.decision_function`` with
``decision_function_shape='ovr'`` (one-vs-one votes plus a confidence term bounded in
(-1/3, 1/3)), so ``argmax`` agrees with ``SVC.predict``.

Both are vectorised over the class pairs (no Python loop per pair): the one-vs-one decision
values are one product of the kernel with a ``(n_sv, n_pairs)`` coefficient matrix, the votes
and confidences products with ``(n_pairs, n_classes)`` pair -> class incidence matrices. They
are built once per :class:`SvmState` (cached on it): dense up to :data:`DENSE_MAX_CLASSES`
classes, sparse above (``(n_classes - 1) * n_sv`` and ``2 * n_pairs`` non-zeros), so a
many-class SVM (object identity) costs no more than a loop over its pairs would. Predicting one
trial (3 contexts x 2 tasks) took 1.3 ms with that loop and 0.5 ms so (BENCHMARKS.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp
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

    @cached_property
    def _pair_matrices(self) -> _PairMatrices:
        # Built on first use; cached_property writes to the instance dict, which a frozen
        # dataclass allows (equality and the bundle only look at the fields).
        return _build_pairs(self)

    @cached_property
    def _sv_sq(self) -> F64Array:
        """``|sv|^2`` per support vector ``(n_sv,)``, computed once (the same numbers every
        :func:`ovo_decision` call would compute again)."""
        sv = self.support_vectors
        out: F64Array = np.einsum("ij,ij->i", sv, sv)
        return out


def ovo_decision(state: SvmState, X: F64Array) -> F64Array:
    """One-vs-one decision values ``(n, n_pairs)``; pair ``(i, j)`` > 0 votes for class ``i``.

    (For a binary SVC the sign is scikit-learn's: > 0 means the second class.)
    """
    sv = state.support_vectors
    sq = np.einsum("ij,ij->i", X, X)[:, None] + state._sv_sq[None, :]
    sq -= 2.0 * (X @ sv.T)
    np.maximum(sq, 0.0, out=sq)
    K = np.exp(-state.gamma * sq)  # (n, n_sv)
    out = _pairs(state).coef.times(K)  # (n, n_pairs)
    out += state.intercept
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
    pairs = _pairs(state)
    # Pair (i, j) votes for i when its value is > 0, else for j; its confidence counts +d for i
    # and -d for j.
    win = (dec > 0).astype(np.float64)
    votes = pairs.first.times(win) + pairs.second.times(1.0 - win)
    confidence = pairs.sign.times(dec)
    # Bound the confidence so it only breaks ties between vote counts.
    scaled = confidence / (3.0 * (np.abs(confidence) + 1.0))
    return votes + scaled


DENSE_MAX_CLASSES = 10
"""Up to this many classes the pair matrices are dense (a BLAS product is fastest there)."""


@dataclass(frozen=True)
class _Right:
    """A matrix ``M`` ``(a, b)`` to multiply rows by: ``times(X (n, a)) = X @ M`` ``(n, b)``.

    Kept dense, or sparse as ``M'`` in CSR (``(M' X')'``: scipy multiplies CSR by a dense
    matrix without a Python loop).
    """

    dense: F64Array | None
    sparse_t: sp.csr_array | None

    @classmethod
    def build(cls, M: sp.csr_array, dense: bool) -> _Right:
        """From a sparse ``M``."""
        return cls(M.toarray(), None) if dense else cls(None, sp.csr_array(M.T))

    def times(self, X: F64Array) -> F64Array:
        """``X @ M``."""
        if self.dense is not None:
            product: F64Array = X @ self.dense
            return product
        assert self.sparse_t is not None
        out: F64Array = np.asarray(self.sparse_t @ X.T, dtype=np.float64).T
        return out


@dataclass(frozen=True)
class _PairMatrices:
    """Matrices of an SVM's class pairs ``p = (i, j)``, ``i < j``, in libsvm's order.

    ``coef`` ``(n_sv, n_pairs)``: column ``p`` holds ``dual_coef[j - 1]`` on class ``i``'s
    support vectors and ``dual_coef[i]`` on class ``j``'s, zero elsewhere; ``first`` /
    ``second`` ``(n_pairs, n_classes)``: 1 where class ``i`` / ``j`` of pair ``p`` is that
    class; ``sign = first - second``.
    """

    coef: _Right
    first: _Right
    second: _Right
    sign: _Right


def _pairs(state: SvmState) -> _PairMatrices:
    """The :class:`_PairMatrices` of ``state``, built on first use and kept on it."""
    return state._pair_matrices


def _build_pairs(state: SvmState) -> _PairMatrices:
    """Build the :class:`_PairMatrices` of ``state``."""
    starts = np.concatenate([[0], np.cumsum(state.n_support)])
    n_classes = state.n_classes
    rows, cols, vals, first, second = [], [], [], [], []
    p = 0
    for i in range(n_classes):
        si = np.arange(starts[i], starts[i + 1])
        for j in range(i + 1, n_classes):
            sj = np.arange(starts[j], starts[j + 1])
            rows += [si, sj]
            cols.append(np.full(si.size + sj.size, p))
            vals += [state.dual_coef[j - 1, si], state.dual_coef[i, sj]]
            first.append(i)
            second.append(j)
            p += 1
    n_sv = state.support_vectors.shape[0]
    dense = n_classes <= DENSE_MAX_CLASSES
    coef = sp.csr_array((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                        shape=(n_sv, p))
    index = np.arange(p)
    ones = np.ones(p)
    to_first = sp.csr_array((ones, (index, np.asarray(first))), shape=(p, n_classes))
    to_second = sp.csr_array((ones, (index, np.asarray(second))), shape=(p, n_classes))
    return _PairMatrices(
        coef=_Right.build(coef, dense),
        first=_Right.build(to_first, dense),
        second=_Right.build(to_second, dense),
        sign=_Right.build(sp.csr_array(to_first - to_second), dense),
    )
