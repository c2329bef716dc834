"""KEMA: kernel manifold alignment of N robots into one latent space (Tuia & Camps-Valls 2016).

The math, as METHOD.md ("Projections") and the paper write it, for domains ``d = 1..N`` with
``n_d`` rows each and ``n = sum(n_d)``:

- ``K = blockdiag(K_1, ..., K_N)``, ``K_d[i, j] = exp(-|x_i - x_j|^2 / (2 sigma_d^2))`` with
  ``sigma_d = sigma_scale * mean pairwise distance`` of domain ``d``'s rows (or given).
- ``W = blockdiag(G_1, ..., G_N)``: binary kNN graph of each domain, symmetrised; ``L = D - W``.
- ``Ws[i, j] = 1`` if rows ``i`` and ``j`` (of any domains) carry the same label, ``Wd[i, j] = 1``
  if different labels; rows/columns of unlabeled rows (label ``""``) are zero; both rescaled to
  the total weight of ``W`` (``Ws`` counts its diagonal: a row has its own label; diagonals never
  change a Laplacian, only this rescaling). ``Ls``, ``Ld`` are their Laplacians.
- ``A = (1 - mu) L + mu Ls``, ``B = Ld``; solve ``K A K alpha = lambda K B K alpha`` and keep the
  eigenvectors of the smallest ``lambda``, normalised to ``alpha' K B K alpha = 1``.
- A row ``x`` of domain ``d`` projects to ``K_d(X_d, x)' E_d`` (``E_d``: domain ``d``'s block of
  the eigenvectors), z-scored with that domain's training statistics.

How it is solved (never an ``n x n`` inverse, never a dense ``n x n`` ``A`` or ``B``):

1. Factor each ``K_d = Phi_d Phi_d'`` with ``Phi_d = V_d Lambda_d^(1/2)`` from ``eigh(K_d)``,
   dropping eigenvalues below ``tol * max`` (the numerical null space of ``K_d``). Every
   ``alpha`` in the range of ``K`` is ``alpha_d = V_d Lambda_d^(-1/2) w_d``, and
   ``K A K alpha = lambda K B K alpha`` becomes the small pencil
   ``(Phi' A Phi) w = lambda (Phi' B Phi) w`` with the same ``lambda`` and
   ``alpha' K B K alpha = w' (Phi' B Phi) w``. ``Phi' L Phi`` uses the sparse graph, and
   ``Phi' Ls Phi``, ``Phi' Ld Phi`` use per-class sums, so ``Ws`` and ``Wd`` are never built.
2. ``Phi' B Phi`` is singular (``Ld`` has the constant vector and every unlabeled row in its
   null space). ``eigh`` it, keep eigenvalues above ``tol * max`` (range ``U``, eigenvalues
   ``S``; null space ``V``), and whiten: ``w = U S^(-1/2) beta + V b``. The null-space rows of
   the pencil force ``b = -P_VV^+ P_VU S^(-1/2) beta`` (``P = Phi' A Phi``; ``P_VV^+`` a
   truncated eigen-pseudo-inverse), which leaves the symmetric standard problem
   ``S^(-1/2) (P_UU - P_UV P_VV^+ P_VU) S^(-1/2) beta = lambda beta`` for ``scipy.linalg.eigh``.
   When every row is labeled ``P_UV`` vanishes and this is plain whitening.
3. ``n_components_ = min(max_components, rank(K A K), rank(K B K))`` (numerical ranks, relative
   tolerance ``tol``); the smallest eigenvalues win; each eigenvector's largest-magnitude entry
   of ``alpha`` is made positive, so the output is deterministic.

The optional ``approximation="nystroem"`` replaces step 1's ``Phi_d`` by the Nystroem map of
``n_landmarks`` random rows per domain (``Phi_d = K_d(X_d, X_m) U_m Lambda_m^(-1/2)``), so a fit
costs ``O(n m^2)`` time and ``O(n m)`` memory instead of ``O(n^3)`` and ``O(n^2)``. With every row
a landmark it is the exact method.
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict
from collections.abc import Callable, Mapping, Sequence
from typing import Any, TypeVar

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp

from ikt_ros.errors import ConfigError, ModelError
from ikt_ros.projection.graphs import distance_graph, rbf_kernel
from ikt_ros.projection.pencil import pencil, solve_pencil, truncated_eigh

F64 = npt.NDArray[np.float64]

APPROXIMATIONS: tuple[str, ...] = ("exact", "nystroem")
"""Values of ``KEMA(approximation=...)``; their index is stored by :meth:`KEMA.to_arrays`."""

FORMAT_VERSION = 1
"""Version of the :meth:`KEMA.to_arrays` layout."""

MEMO_ENTRIES = 8
"""Per-domain results :func:`_memo` keeps (least recently used out): a domain's kNN graph,
its kernel's factors and its training kernel, each a function of the domain's rows only."""

MEMO_MIN_CELLS = 10_000
"""Kernels smaller than this many entries are computed, not looked up (run-time rows)."""

_MEMO: OrderedDict[tuple[Any, ...], Any] = OrderedDict()
_T = TypeVar("_T")


def _digest(X: F64) -> tuple[Any, ...]:
    """A key for the content of ``X``: shape, dtype, memory order and a hash of the bytes."""
    view = np.ascontiguousarray(X)
    return (X.shape, X.dtype.str, bool(X.flags.c_contiguous),
            hashlib.blake2b(view.data, digest_size=16).digest())


def _memo(key: tuple[Any, ...], compute: Callable[[], _T]) -> _T:
    """``compute()``, or its earlier result for the same ``key`` in this process.

    Fits of one context's held-out folds (:func:`ikt_ros.gating.model.held_out_kema_proba`)
    share the source domain's rows: its kNN graph, the eigen-decomposition of its kernel and
    the kernel of its training rows are then computed once, not once a fold (the same numbers:
    the results of the first computation). Callers must not modify what it returns.
    """
    if key in _MEMO:
        _MEMO.move_to_end(key)
        return _MEMO[key]  # type: ignore[no-any-return]
    value = compute()
    _read_only(value)
    _MEMO[key] = value
    while len(_MEMO) > MEMO_ENTRIES:
        _MEMO.popitem(last=False)
    return value


def _read_only(value: Any) -> None:
    """Make every numpy array in ``value`` (a tuple of arrays, a sparse matrix) read-only, so
    that a caller that writes into a memoised result fails instead of changing later fits."""
    items = value if isinstance(value, tuple) else (value,)
    for item in items:
        arrays = [getattr(item, name, None) for name in ("data", "indices", "indptr")] \
            if sp.issparse(item) else [item]
        for array in arrays:
            if isinstance(array, np.ndarray):
                array.flags.writeable = False


def _graph_of(X: F64, k: int) -> Callable[[], tuple[float, sp.csr_matrix]]:
    """``distance_graph(X, k)``, deferred (for :func:`_memo`)."""
    return lambda: distance_graph(X, k)


def clear_memo() -> None:
    """Forget every memoised per-domain result (:func:`_memo`)."""
    _MEMO.clear()


class KEMA:
    """Kernel manifold alignment, scikit-learn style (``__init__`` only stores the arguments).

    Parameters: ``mu`` in ``[0, 1]`` weighs label similarity against geometry; ``n_neighbors``
    is ``k`` of each domain's kNN graph (clipped to ``n_d - 1``); ``sigma_scale`` multiplies each
    domain's mean pairwise distance to give its RBF width, unless ``sigmas`` gives one width per
    domain (feature units); ``max_components`` caps the latent dimension; ``tol`` is the relative
    eigenvalue tolerance of every numerical rank and range reduction (the entries of ``E_d``
    grow like ``tol^(-1/2)``, and so does the rounding error of an out-of-sample projection:
    with the default ``1e-8`` a training row projects to within ~1e-8 of its in-sample value,
    with ``1e-10`` only ~1e-6, at no gain in accuracy on our tests); ``approximation`` is
    ``"exact"`` or ``"nystroem"`` (with ``n_landmarks`` rows per domain drawn with
    ``random_state``).

    Learned state (after :meth:`fit`): ``n_components_``, ``n_domains_``, ``n_features_in_``
    (``D_d`` per domain), ``sigmas_`` ``(N,)``,
    ``eigenvalues_`` ``(n_components_,)`` ascending, and per domain ``basis_[d]`` ``(m_d, D_d)``
    (the training rows, or the landmarks), ``alpha_[d]`` ``(m_d, n_components_)`` (``E_d``),
    ``mean_[d]`` and ``std_[d]`` ``(n_components_,)`` (the z-scoring statistics). After
    :meth:`fit` only (not kept by :meth:`to_arrays`): ``train_embedding_[d]``
    ``(n_d, n_components_)``, the z-scored training projections.
    """

    def __init__(
        self,
        *,
        mu: float = 0.5,
        n_neighbors: int = 10,
        sigma_scale: float = 15.0,
        max_components: int = 100,
        sigmas: Sequence[float] | None = None,
        tol: float = 1e-8,
        approximation: str = "exact",
        n_landmarks: int = 1000,
        random_state: int = 0,
    ) -> None:
        self.mu = mu
        self.n_neighbors = n_neighbors
        self.sigma_scale = sigma_scale
        self.max_components = max_components
        self.sigmas = sigmas
        self.tol = tol
        self.approximation = approximation
        self.n_landmarks = n_landmarks
        self.random_state = random_state

    # -- public API ------------------------------------------------------------------------

    def get_params(self) -> dict[str, Any]:
        """The constructor arguments as a JSON-able dict (``sigmas`` as a list or None)."""
        return {
            "mu": float(self.mu),
            "n_neighbors": int(self.n_neighbors),
            "sigma_scale": float(self.sigma_scale),
            "max_components": int(self.max_components),
            "sigmas": None if self.sigmas is None else [float(s) for s in self.sigmas],
            "tol": float(self.tol),
            "approximation": str(self.approximation),
            "n_landmarks": int(self.n_landmarks),
            "random_state": int(self.random_state),
        }

    def fit(self, Xs: Sequence[npt.ArrayLike], ys: Sequence[npt.ArrayLike]) -> KEMA:
        """Learn the projections of ``N >= 2`` domains.

        ``Xs[d]``: ``(n_d, D_d)`` finite features of domain (robot) ``d``, any units (the kernel
        width follows them). ``ys[d]``: ``(n_d,)`` string labels; ``""`` marks an unlabeled row.
        Every domain needs a labeled row and at least two distinct labels must occur overall.
        """
        self._check_params()
        X_list, codes, _ = _check_data(Xs, ys)
        n_domains = len(X_list)
        if self.sigmas is not None and len(self.sigmas) != n_domains:
            raise ConfigError(f"KEMA sigmas: {len(self.sigmas)} widths for {n_domains} domains")
        sigmas: list[float] = []
        graphs: list[sp.csr_matrix] = []
        for d, X in enumerate(X_list):
            k = min(self.n_neighbors, X.shape[0] - 1)
            mean_distance, W_d = _memo(("graph", _digest(X), k), _graph_of(X, k))
            sigma = self.sigma_scale * mean_distance if self.sigmas is None else self.sigmas[d]
            if not sigma > 0.0:
                raise ModelError(f"KEMA: domain {d} has all rows identical (sigma = 0)")
            sigmas.append(float(sigma))
            graphs.append(W_d)

        rng = np.random.default_rng(self.random_state)
        bases: list[F64] = []
        coefs: list[F64] = []
        phis: list[F64] = []
        for X, sigma in zip(X_list, sigmas, strict=True):
            basis, coef, phi = self._feature_map(X, sigma, rng)
            bases.append(basis)
            coefs.append(coef)
            phis.append(phi)

        P, Q = pencil(phis, codes, graphs, float(self.mu))
        eigenvalues, w = solve_pencil(P, Q, int(self.max_components), float(self.tol))
        sizes = [phi.shape[1] for phi in phis]
        w_blocks = np.split(w, np.cumsum(sizes)[:-1], axis=0)
        alphas = [coef @ w_d for coef, w_d in zip(coefs, w_blocks, strict=True)]
        # Deterministic signs: the largest-|.| entry of each column of alpha is positive.
        stacked = np.vstack(alphas)
        pivot = stacked[np.argmax(np.abs(stacked), axis=0), np.arange(stacked.shape[1])]
        signs = np.where(pivot < 0.0, -1.0, 1.0)
        alphas = [a * signs for a in alphas]
        w_blocks = [b * signs for b in w_blocks]

        self.n_domains_ = n_domains
        self.n_features_in_ = [X.shape[1] for X in X_list]
        self.sigmas_ = np.asarray(sigmas)
        self.eigenvalues_ = eigenvalues
        self.n_components_ = int(eigenvalues.shape[0])
        self.basis_ = bases
        self.alpha_ = alphas
        self.mean_ = []
        self.std_ = []
        self.train_embedding_: list[F64] = []
        for phi, w_d in zip(phis, w_blocks, strict=True):
            Z = phi @ w_d  # = K_d E_d on the training rows
            mean, std = Z.mean(axis=0), _safe_std(Z)
            self.mean_.append(mean)
            self.std_.append(std)
            self.train_embedding_.append((Z - mean) / std)
        return self

    def transform(self, X: npt.ArrayLike, domain: int) -> F64:
        """Project rows ``X (m, D_d)`` of domain ``domain``: ``(m, n_components_)`` float64.

        ``K_d(X_d, X)' E_d``, z-scored with the statistics of that domain's training rows.
        """
        self._check_fitted()
        if isinstance(domain, bool) or not isinstance(domain, (int, np.integer)):
            raise ModelError(f"KEMA.transform: domain must be an int, got {domain!r}")
        if not 0 <= domain < self.n_domains_:
            raise ModelError(
                f"KEMA.transform: domain {domain} out of range (fitted on {self.n_domains_})"
            )
        d = int(domain)
        X64 = _as_matrix(X, f"KEMA.transform: X of domain {d}")
        if X64.shape[1] != self.n_features_in_[d]:
            raise ModelError(
                f"KEMA.transform: domain {d} has {self.n_features_in_[d]} features, "
                f"X has {X64.shape[1]}"
            )
        Z = self._kernel(X64, self.basis_[d], float(self.sigmas_[d])) @ self.alpha_[d]
        out: F64 = (Z - self.mean_[d]) / self.std_[d]
        return out

    def fit_transform(
        self, Xs: Sequence[npt.ArrayLike], ys: Sequence[npt.ArrayLike]
    ) -> list[F64]:
        """:meth:`fit`, then the z-scored training projections, one ``(n_d, n_components_)``."""
        self.fit(Xs, ys)
        return [Z.copy() for Z in self.train_embedding_]

    def to_arrays(self) -> dict[str, np.ndarray]:
        """Everything :meth:`transform` needs, as plain float64/int64 arrays (npz-safe).

        Keys: ``format_version``, ``n_domains``, ``sigmas`` ``(N,)``, ``eigenvalues``,
        ``basis_<d>``, ``alpha_<d>``, ``mean_<d>``, ``std_<d>`` per domain, and the
        hyper-parameters as 0-d arrays ``param_<name>`` (``param_approximation`` is the index
        into :data:`APPROXIMATIONS`; ``param_sigmas`` only when ``sigmas`` was given).
        """
        self._check_fitted()
        params = self.get_params()
        out: dict[str, np.ndarray] = {
            "format_version": np.asarray(FORMAT_VERSION, dtype=np.int64),
            "n_domains": np.asarray(self.n_domains_, dtype=np.int64),
            "sigmas": self.sigmas_.astype(np.float64),
            "eigenvalues": self.eigenvalues_.astype(np.float64),
        }
        for name in ("mu", "sigma_scale", "tol"):
            out[f"param_{name}"] = np.asarray(params[name], dtype=np.float64)
        for name in ("n_neighbors", "max_components", "n_landmarks", "random_state"):
            out[f"param_{name}"] = np.asarray(params[name], dtype=np.int64)
        out["param_approximation"] = np.asarray(
            APPROXIMATIONS.index(self.approximation), dtype=np.int64
        )
        if params["sigmas"] is not None:
            out["param_sigmas"] = np.asarray(params["sigmas"], dtype=np.float64)
        for d in range(self.n_domains_):
            out[f"basis_{d}"] = self.basis_[d].astype(np.float64)
            out[f"alpha_{d}"] = self.alpha_[d].astype(np.float64)
            out[f"mean_{d}"] = self.mean_[d].astype(np.float64)
            out[f"std_{d}"] = self.std_[d].astype(np.float64)
        return out

    @classmethod
    def from_arrays(
        cls, arrays: Mapping[str, np.ndarray], params: Mapping[str, Any] | None = None
    ) -> KEMA:
        """Rebuild a fitted model from :meth:`to_arrays` output (no training data needed).

        ``params``, if given (e.g. :meth:`get_params` stored as JSON), must agree with the
        hyper-parameters stored in ``arrays``. Raises :class:`ModelError` on anything missing
        or inconsistent.
        """
        try:
            version = int(arrays["format_version"])
            if version != FORMAT_VERSION:
                raise ModelError(f"KEMA arrays: format_version {version}, expected 1")
            n_domains = int(arrays["n_domains"])
            code = int(arrays["param_approximation"])
            if not 0 <= code < len(APPROXIMATIONS):
                raise ModelError(f"KEMA arrays: unknown param_approximation {code}")
            model = cls(
                mu=float(arrays["param_mu"]),
                n_neighbors=int(arrays["param_n_neighbors"]),
                sigma_scale=float(arrays["param_sigma_scale"]),
                max_components=int(arrays["param_max_components"]),
                sigmas=(
                    None
                    if "param_sigmas" not in arrays
                    else [float(s) for s in np.asarray(arrays["param_sigmas"]).ravel()]
                ),
                tol=float(arrays["param_tol"]),
                approximation=APPROXIMATIONS[code],
                n_landmarks=int(arrays["param_n_landmarks"]),
                random_state=int(arrays["param_random_state"]),
            )
            sigmas = np.asarray(arrays["sigmas"], dtype=np.float64)
            eigenvalues = np.asarray(arrays["eigenvalues"], dtype=np.float64)
            bases = [np.asarray(arrays[f"basis_{d}"], dtype=np.float64) for d in range(n_domains)]
            alphas = [np.asarray(arrays[f"alpha_{d}"], dtype=np.float64) for d in range(n_domains)]
            means = [np.asarray(arrays[f"mean_{d}"], dtype=np.float64) for d in range(n_domains)]
            stds = [np.asarray(arrays[f"std_{d}"], dtype=np.float64) for d in range(n_domains)]
        except KeyError as err:
            raise ModelError(f"KEMA arrays: missing key {err}") from err
        except (TypeError, ValueError) as err:
            raise ModelError(f"KEMA arrays: malformed value: {err}") from err
        n_comp = eigenvalues.shape[0] if eigenvalues.ndim == 1 else -1
        ok = n_domains >= 2 and n_comp >= 1 and sigmas.shape == (n_domains,)
        for basis, alpha, mean, std in zip(bases, alphas, means, stds, strict=True):
            ok = ok and basis.ndim == 2 and alpha.shape == (basis.shape[0], n_comp)
            ok = ok and mean.shape == (n_comp,) and std.shape == (n_comp,)
        if not ok:
            raise ModelError("KEMA arrays: inconsistent shapes")
        if params is not None and dict(params) != model.get_params():
            raise ModelError("KEMA arrays: params disagree with the stored hyper-parameters")
        model.n_domains_ = n_domains
        model.n_features_in_ = [b.shape[1] for b in bases]
        model.sigmas_ = sigmas
        model.eigenvalues_ = eigenvalues
        model.n_components_ = n_comp
        model.basis_ = bases
        model.alpha_ = alphas
        model.mean_ = means
        model.std_ = stds
        return model

    # -- internals -------------------------------------------------------------------------

    def _check_params(self) -> None:
        """Raise :class:`ConfigError` for any invalid hyper-parameter."""

        def is_int(v: object) -> bool:
            return isinstance(v, (int, np.integer)) and not isinstance(v, bool)

        if not (isinstance(self.mu, (int, float)) and 0.0 <= self.mu <= 1.0):
            raise ConfigError(f"KEMA mu={self.mu!r}: expected a number in [0, 1]")
        if not (is_int(self.n_neighbors) and self.n_neighbors >= 1):
            raise ConfigError(f"KEMA n_neighbors={self.n_neighbors!r}: expected an int >= 1")
        if not (isinstance(self.sigma_scale, (int, float)) and self.sigma_scale > 0):
            raise ConfigError(f"KEMA sigma_scale={self.sigma_scale!r}: expected a number > 0")
        if not (is_int(self.max_components) and self.max_components >= 1):
            raise ConfigError(
                f"KEMA max_components={self.max_components!r}: expected an int >= 1"
            )
        if not (isinstance(self.tol, float) and 0.0 < self.tol < 1.0):
            raise ConfigError(f"KEMA tol={self.tol!r}: expected a float in (0, 1)")
        if self.approximation not in APPROXIMATIONS:
            raise ConfigError(
                f"KEMA approximation={self.approximation!r}: expected one of {APPROXIMATIONS}"
            )
        if not (is_int(self.n_landmarks) and self.n_landmarks >= 2):
            raise ConfigError(f"KEMA n_landmarks={self.n_landmarks!r}: expected an int >= 2")
        if self.sigmas is not None and not all(
            isinstance(s, (int, float)) and s > 0 for s in self.sigmas
        ):
            raise ConfigError(f"KEMA sigmas={self.sigmas!r}: expected positive numbers")

    def _feature_map(self, X: F64, sigma: float, rng: np.random.Generator) -> tuple[F64, F64, F64]:
        """Factor domain ``d``'s kernel: ``(basis (m, D), coef (m, r), Phi (n, r))``.

        ``K_d ~= Phi Phi'`` and ``K_d(basis, x)' coef = phi(x)`` for any row ``x``.
        """
        n = X.shape[0]
        if self.approximation == "nystroem" and self.n_landmarks < n:
            landmarks = np.sort(rng.choice(n, size=self.n_landmarks, replace=False))
            basis = X[landmarks]
            K_nm = rbf_kernel(X, basis, sigma)  # K_d(X_d, X_m): (n, m)
            lam, U = truncated_eigh(K_nm[landmarks], self.tol)  # K_mm = U lam U'
            coef = U / np.sqrt(lam)
            return basis, coef, K_nm @ coef
        tol = float(self.tol)

        def factor() -> tuple[F64, F64]:
            K_d = self._kernel(X, X, sigma)  # K_d: (n, n)
            lam, V = truncated_eigh(K_d, tol)  # K_d = V lam V'
            return V / np.sqrt(lam), V * np.sqrt(lam)

        coef, phi = _memo(("factor", _digest(X), sigma, tol), factor)
        return X, coef, phi

    @staticmethod
    def _kernel(A: F64, B: F64, sigma: float) -> F64:
        """``rbf_kernel(A, B, sigma)``, memoised for large kernels (a domain's training rows
        against themselves, in :meth:`fit` and again in :meth:`transform` of those rows)."""
        if A.shape[0] * B.shape[0] < MEMO_MIN_CELLS:
            return rbf_kernel(A, B, sigma)
        # ``A is B`` in the key: numpy multiplies ``X @ X.T`` by a symmetric product (syrk),
        # whose last bits differ from those of a copy of X times X (gemm)
        return _memo(("kernel", _digest(A), _digest(B), A is B, sigma),
                     lambda: rbf_kernel(A, B, sigma))

    def _check_fitted(self) -> None:
        if not hasattr(self, "alpha_"):
            raise ModelError("KEMA is not fitted: call fit() or from_arrays() first")

    # Set by fit() / from_arrays(); declared for mypy.
    n_domains_: int
    n_features_in_: list[int]
    sigmas_: F64
    eigenvalues_: F64
    n_components_: int
    basis_: list[F64]
    alpha_: list[F64]
    mean_: list[F64]
    std_: list[F64]


def _safe_std(Z: F64) -> F64:
    """Population std of each column of ``Z``; a (near-)constant column gets 1, not 0."""
    std = Z.std(axis=0)
    floor = 1e-12 * max(float(std.max(initial=0.0)), float(np.abs(Z).max(initial=0.0)), 1e-300)
    return np.where(std > floor, std, 1.0)


def _as_matrix(X: npt.ArrayLike, what: str) -> F64:
    """``X`` as a finite 2-D float64 array, or :class:`ModelError` naming ``what``."""
    try:
        X64 = np.asarray(X, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ModelError(f"{what}: not numeric: {err}") from err
    if X64.ndim != 2 or X64.shape[1] == 0:
        raise ModelError(f"{what}: expected a 2-D array (n, D) with D >= 1, got {X64.shape}")
    if not np.all(np.isfinite(X64)):
        raise ModelError(f"{what}: contains NaN or infinity")
    return X64


def _check_data(
    Xs: Sequence[npt.ArrayLike], ys: Sequence[npt.ArrayLike]
) -> tuple[list[F64], list[npt.NDArray[np.int64]], list[str]]:
    """Validate the domains; return float64 features, class codes (-1 unlabeled) and classes."""
    if isinstance(Xs, np.ndarray) or isinstance(ys, np.ndarray):
        raise ModelError("KEMA.fit: Xs and ys must be sequences with one array per domain")
    if len(Xs) != len(ys):
        raise ModelError(f"KEMA.fit: {len(Xs)} feature arrays but {len(ys)} label arrays")
    if len(Xs) < 2:
        raise ModelError(f"KEMA.fit: needs at least 2 domains, got {len(Xs)}")
    # Copies: the model keeps the training rows as its kernel basis.
    X_list = [_as_matrix(X, f"KEMA.fit: Xs[{d}]").copy() for d, X in enumerate(Xs)]
    labels: list[npt.NDArray[np.str_]] = []
    for d, (X, y) in enumerate(zip(X_list, ys, strict=True)):
        if X.shape[0] < 2:
            raise ModelError(f"KEMA.fit: domain {d} has {X.shape[0]} rows, needs at least 2")
        y_arr = np.asarray(y)
        if y_arr.shape != (X.shape[0],):
            raise ModelError(
                f"KEMA.fit: ys[{d}] has shape {y_arr.shape}, expected ({X.shape[0]},)"
            )
        if not (y_arr.dtype.kind == "U" or all(isinstance(v, str) for v in y_arr.tolist())):
            raise ModelError(f"KEMA.fit: ys[{d}] must hold strings ('' = unlabeled)")
        labels.append(y_arr.astype(str))
        if not np.any(labels[-1] != ""):
            raise ModelError(f"KEMA.fit: domain {d} has no labeled row; it cannot be aligned")
    classes = sorted(set().union(*(set(y.tolist()) for y in labels)) - {""})
    if len(classes) < 2:
        raise ModelError(f"KEMA.fit: needs at least 2 distinct labels, got {classes}")
    lookup = {c: i for i, c in enumerate(classes)}
    codes = [np.array([lookup.get(v, -1) for v in y.tolist()], dtype=np.int64) for y in labels]
    return X_list, codes, classes
