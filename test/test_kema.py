"""Tests of ikt_ros.projection.kema: invariants of kernel manifold alignment."""

from __future__ import annotations

import io
import subprocess
import sys

import numpy as np
import pytest
import scipy.linalg as la

from ikt_ros.errors import ConfigError, ModelError
from ikt_ros.projection.kema import KEMA

N_CLASSES = 4


class Toy:
    """Robots that observe the same 3-d latent object property through different nonlinear maps.

    Domain 0 has 6 features, domain 1 has 9 and domain 2 has 4; class ``c`` is a cluster in the
    latent space. ``sample(d, n_per)`` draws ``n_per`` rows per class from domain ``d``.
    """

    def __init__(self, seed: int = 0) -> None:
        rng = np.random.default_rng(seed)
        self.rng = rng
        self.centers = rng.normal(size=(N_CLASSES, 3)) * 2.0
        self.maps = [rng.normal(size=(3, 6)), rng.normal(size=(3, 9)), rng.normal(size=(3, 4))]

    def sample(self, d: int, n_per: int) -> tuple[np.ndarray, np.ndarray]:
        codes = np.repeat(np.arange(N_CLASSES), n_per)
        z = self.centers[codes] + 0.3 * self.rng.normal(size=(codes.shape[0], 3))
        h = z @ self.maps[d]
        if d == 0:
            X = 10.0 * np.tanh(h) - 40.0
        elif d == 1:
            X = np.sin(h) + 0.1 * h**2
        else:
            X = np.exp(0.3 * h)
        return X, np.array([f"class-{c}" for c in codes])


def _nn_accuracy(Z_query: np.ndarray, y_query: np.ndarray, Z_ref: np.ndarray, y_ref: np.ndarray):
    d2 = ((Z_query[:, None, :] - Z_ref[None, :, :]) ** 2).sum(axis=-1)
    return float(np.mean(y_ref[d2.argmin(axis=1)] == y_query))


@pytest.fixture(scope="module")
def toy() -> Toy:
    return Toy(0)


@pytest.fixture(scope="module")
def two_domains(toy: Toy) -> tuple[list[np.ndarray], list[np.ndarray]]:
    X0, y0 = toy.sample(0, 20)
    X1, y1 = toy.sample(1, 15)
    return [X0, X1], [y0, y1]


def test_same_class_rows_of_both_domains_meet(toy: Toy, two_domains) -> None:
    Xs, ys = two_domains
    model = KEMA(max_components=N_CLASSES - 1)
    Z0, Z1 = model.fit_transform(Xs, ys)
    assert model.n_components_ == N_CLASSES - 1
    assert Z0.shape == (80, 3) and Z1.shape == (60, 3)
    # Novel target rows, projected out of sample, find same-class source rows (chance 0.25).
    X_new, y_new = toy.sample(1, 25)
    assert _nn_accuracy(model.transform(X_new, 1), y_new, Z0, ys[0]) >= 0.9
    # And the other way round.
    X_new0, y_new0 = toy.sample(0, 25)
    assert _nn_accuracy(model.transform(X_new0, 0), y_new0, Z1, ys[1]) >= 0.9
    # Mean cross-domain distance: same class much closer than different class.
    d = np.sqrt(((Z0[:, None, :] - Z1[None, :, :]) ** 2).sum(axis=-1))
    same = ys[0][:, None] == ys[1][None, :]
    assert d[same].mean() < 0.5 * d[~same].mean()


def test_latent_dims_are_z_scored_per_domain(two_domains) -> None:
    Xs, ys = two_domains
    for Z in KEMA(max_components=5).fit_transform(Xs, ys):
        np.testing.assert_allclose(Z.mean(axis=0), 0.0, atol=1e-9)
        np.testing.assert_allclose(Z.std(axis=0), 1.0, rtol=1e-9)


def test_out_of_sample_transform_of_training_rows_equals_in_sample(two_domains) -> None:
    Xs, ys = two_domains
    model = KEMA(max_components=8)
    Zs = model.fit_transform(Xs, ys)
    for d in range(2):
        # z-scored units; the residual is the rounding of K_d(X_d, x)' E_d (see KEMA's ``tol``)
        np.testing.assert_allclose(model.transform(Xs[d], d), Zs[d], rtol=0, atol=1e-6)


def _dense_reference(Xs, ys, *, sigma_scale: float, k: int, mu: float):
    """K A K and K B K built densely from METHOD.md's definitions, independent of kema.py."""
    Ks, Gs = [], []
    for X in Xs:
        d2 = ((X[:, None, :] - X[None, :, :]) ** 2).sum(axis=-1)
        n = X.shape[0]
        sigma = sigma_scale * np.sqrt(d2).sum() / (n * (n - 1))
        Ks.append(np.exp(-d2 / (2.0 * sigma**2)))
        np.fill_diagonal(d2, np.inf)
        G = np.zeros((n, n))
        for i, nearest in enumerate(np.argsort(d2, axis=1)[:, :k]):
            G[i, nearest] = 1.0
        Gs.append(np.maximum(G, G.T))
    K, W = la.block_diag(*Ks), la.block_diag(*Gs)
    y = np.concatenate(ys)
    lab = y != ""
    both = lab[:, None] & lab[None, :]
    Ws = ((y[:, None] == y[None, :]) & both).astype(float)
    Wd = ((y[:, None] != y[None, :]) & both).astype(float)
    Ws *= W.sum() / Ws.sum()
    Wd *= W.sum() / Wd.sum()

    def laplacian(M: np.ndarray) -> np.ndarray:
        return np.diag(M.sum(axis=1)) - M

    A = (1.0 - mu) * laplacian(W) + mu * laplacian(Ws)
    B = laplacian(Wd)
    return K @ A @ K, K @ B @ K


@pytest.mark.parametrize("unlabeled", [False, True])
def test_reduced_solve_agrees_with_dense_generalized_eig(unlabeled: bool) -> None:
    rng = np.random.default_rng(1)
    X0, X1 = rng.normal(size=(14, 3)), rng.normal(size=(12, 5))
    y0 = np.array(list("abcab" * 3)[:14])
    y1 = np.array(list("cbaac" * 3)[:12])
    if unlabeled:
        y0[[2, 7]] = ""
        y1[0] = ""
    # A narrow kernel keeps K well conditioned, so the dense pencil is a fair reference.
    model = KEMA(sigma_scale=0.4, n_neighbors=3, max_components=50).fit([X0, X1], [y0, y1])
    KAK, KBK = _dense_reference([X0, X1], [y0, y1], sigma_scale=0.4, k=3, mu=0.5)
    # Deflate the common null space of the pencil (the constant direction), then solve densely.
    common = la.null_space(np.vstack([KAK, KBK]), rcond=1e-10)
    C = la.null_space(common.T)
    ev, vec = la.eig(C.T @ KAK @ C, C.T @ KBK @ C)
    finite = np.isfinite(ev) & (np.abs(ev) < 1e8)
    order = np.argsort(np.where(finite, ev.real, np.inf))[: int(finite.sum())]
    ref = ev.real[order]
    assert model.n_components_ == ref.shape[0]
    np.testing.assert_allclose(model.eigenvalues_, ref, rtol=1e-7, atol=1e-9)
    alpha = np.vstack(model.alpha_)
    # alpha' K B K alpha = I
    np.testing.assert_allclose(alpha.T @ KBK @ alpha, np.eye(alpha.shape[1]), atol=1e-7)
    # Eigenvectors agree (modulo the deflated null direction) for the first well-separated ones.
    n = 4
    assert np.min(np.diff(ref[: n + 1])) > 1e-3
    angles = la.subspace_angles(C @ vec[:, order[:n]].real, C @ (C.T @ alpha[:, :n]))
    assert np.max(angles) < 1e-6


def test_unlabeled_rows_are_allowed(toy: Toy, two_domains) -> None:
    Xs, ys = two_domains
    y_partial = [ys[0].copy(), ys[1].copy()]
    y_partial[1][::3] = ""  # a third of the target rows unlabeled
    model = KEMA(max_components=N_CLASSES - 1)
    Z0, Z1 = model.fit_transform(Xs, y_partial)
    assert np.all(np.isfinite(Z1))
    X_new, y_new = toy.sample(1, 25)
    assert _nn_accuracy(model.transform(X_new, 1), y_new, Z0, ys[0]) >= 0.85
    # Their projection is not the one of a fully labeled fit: the unlabeled rows count only
    # through the geometry.
    full = KEMA(max_components=N_CLASSES - 1).fit(Xs, ys)
    assert not np.allclose(full.eigenvalues_, model.eigenvalues_)


def test_three_domains(toy: Toy) -> None:
    data = [toy.sample(d, n) for d, n in ((0, 12), (1, 10), (2, 8))]
    Xs, ys = [X for X, _ in data], [y for _, y in data]
    model = KEMA(max_components=N_CLASSES - 1)
    Zs = model.fit_transform(Xs, ys)
    assert model.n_domains_ == 3
    assert [Z.shape for Z in Zs] == [(48, 3), (40, 3), (32, 3)]
    for d in (1, 2):
        X_new, y_new = toy.sample(d, 10)
        assert _nn_accuracy(model.transform(X_new, d), y_new, Zs[0], ys[0]) >= 0.85


def test_deterministic_and_signs_fixed(two_domains) -> None:
    Xs, ys = two_domains
    a = KEMA(max_components=6).fit(Xs, ys)
    b = KEMA(max_components=6).fit([X.copy() for X in Xs], [y.copy() for y in ys])
    for d in range(2):
        np.testing.assert_array_equal(a.alpha_[d], b.alpha_[d])
        np.testing.assert_array_equal(a.transform(Xs[d], d), b.transform(Xs[d], d))
    stacked = np.vstack(a.alpha_)
    pivot = stacked[np.argmax(np.abs(stacked), axis=0), np.arange(stacked.shape[1])]
    assert np.all(pivot > 0)


def test_n_components_is_capped(two_domains) -> None:
    Xs, ys = two_domains
    assert KEMA(max_components=2).fit(Xs, ys).n_components_ == 2
    # With 6 + 5 rows, rank(K B K) <= 11 - 1 caps the default of 100.
    small = KEMA(n_neighbors=3).fit([Xs[0][::14], Xs[1][::12]], [ys[0][::14], ys[1][::12]])
    assert 1 <= small.n_components_ <= 10
    assert np.all(np.diff(small.eigenvalues_) >= 0)


def test_to_arrays_round_trip(two_domains) -> None:
    Xs, ys = two_domains
    model = KEMA(max_components=5, sigmas=[30.0, 5.0]).fit(Xs, ys)
    arrays = model.to_arrays()
    assert all(a.dtype.kind in "fi" for a in arrays.values())
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    buffer.seek(0)
    with np.load(buffer, allow_pickle=False) as loaded:
        restored = KEMA.from_arrays(dict(loaded), model.get_params())
    assert restored.get_params() == model.get_params()
    np.testing.assert_array_equal(restored.sigmas_, [30.0, 5.0])
    for d in range(2):
        np.testing.assert_allclose(
            restored.transform(Xs[d], d), model.transform(Xs[d], d), rtol=0, atol=1e-9
        )
        np.testing.assert_array_equal(restored.alpha_[d], model.alpha_[d])
    broken = dict(arrays)
    del broken["alpha_1"]
    with pytest.raises(ModelError, match="alpha_1"):
        KEMA.from_arrays(broken)
    with pytest.raises(ModelError, match="params disagree"):
        KEMA.from_arrays(arrays, {**model.get_params(), "mu": 0.1})


def test_nystroem_is_close_to_exact(toy: Toy) -> None:
    Xs, ys = map(list, zip(toy.sample(0, 60), toy.sample(1, 50), strict=True))
    X_new, y_new = toy.sample(1, 40)
    exact = KEMA(max_components=N_CLASSES - 1)
    approx = KEMA(max_components=N_CLASSES - 1, approximation="nystroem", n_landmarks=60)
    accuracies = []
    for model in (exact, approx):
        Z0, _ = model.fit_transform(Xs, ys)
        accuracies.append(_nn_accuracy(model.transform(X_new, 1), y_new, Z0, ys[0]))
    assert approx.basis_[0].shape == (60, 6) and approx.basis_[1].shape == (60, 9)
    assert accuracies[0] >= 0.9
    assert accuracies[1] >= accuracies[0] - 0.05
    # With every row a landmark, the approximation is the exact method.
    full = KEMA(max_components=5, approximation="nystroem", n_landmarks=1000).fit(Xs, ys)
    ref = KEMA(max_components=5).fit(Xs, ys)
    np.testing.assert_allclose(full.eigenvalues_, ref.eigenvalues_, rtol=1e-6, atol=1e-9)


def test_misuse_raises_model_error(two_domains) -> None:
    Xs, ys = two_domains
    with pytest.raises(ModelError, match="not fitted"):
        KEMA().transform(Xs[0], 0)
    with pytest.raises(ModelError, match="not fitted"):
        KEMA().to_arrays()
    model = KEMA(max_components=3).fit(Xs, ys)
    with pytest.raises(ModelError, match="domain 0 has 6 features, X has 9"):
        model.transform(Xs[1], 0)
    with pytest.raises(ModelError, match="out of range"):
        model.transform(Xs[0], 2)
    with pytest.raises(ModelError, match="2-D"):
        model.transform(Xs[0][0], 0)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda Xs, ys: ([Xs[0]], [ys[0]]), "at least 2 domains"),
        (lambda Xs, ys: (Xs, [ys[0]]), "2 feature arrays but 1 label"),
        (lambda Xs, ys: (Xs, [ys[0], ys[1][:-1]]), r"ys\[1\] has shape"),
        (lambda Xs, ys: (Xs, [ys[0], np.arange(len(ys[1]))]), "must hold strings"),
        (lambda Xs, ys: (Xs, [ys[0], np.full(len(ys[1]), "")]), "domain 1 has no labeled row"),
        (lambda Xs, ys: (Xs, [np.full(80, "a"), np.full(60, "a")]), "2 distinct labels"),
        (lambda Xs, ys: ([Xs[0], np.where(Xs[1] > 0, np.nan, Xs[1])], ys), "NaN"),
        (lambda Xs, ys: ([Xs[0], Xs[1][:1]], [ys[0], ys[1][:1]]), "needs at least 2"),
        (lambda Xs, ys: ([Xs[0], np.ones((60, 9))], ys), "all rows identical"),
    ],
)
def test_bad_fit_input_raises_model_error(two_domains, change, message: str) -> None:
    Xs, ys = change(*two_domains)
    with pytest.raises(ModelError, match=message):
        KEMA().fit(Xs, ys)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"mu": 1.5},
        {"n_neighbors": 0},
        {"sigma_scale": -1.0},
        {"max_components": 0},
        {"approximation": "random"},
        {"sigmas": [1.0, -2.0]},
    ],
)
def test_bad_hyper_parameters_raise_config_error(two_domains, kwargs) -> None:
    with pytest.raises(ConfigError, match="KEMA"):
        KEMA(**kwargs).fit(*two_domains)


def test_kema_and_augment_do_not_import_torch() -> None:
    code = (
        "import sys, ikt_ros.projection, ikt_ros.projection.kema, ikt_ros.augment; "
        "sys.exit('torch' in sys.modules)"
    )
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0


def test_folds_sharing_a_source_domain_reuse_its_memo_bit_for_bit() -> None:
    """Held-out folds (gating.model.held_out_kema_proba) refit KEMA with the same source rows
    and a part of the target's: the memoised source graph, kernel factors and training kernel
    give exactly the numbers of fits computed from scratch."""
    from ikt_ros.projection import kema as kema_module

    toy = Toy(3)
    Xs, ys = toy.sample(0, 30)  # 120 rows: 14 400 kernel cells, above MEMO_MIN_CELLS
    Xt, yt = toy.sample(1, 15)
    folds = [np.arange(yt.size) % 3 == i for i in range(3)]

    def fits() -> list[tuple[np.ndarray, ...]]:
        out = []
        for held in folds:
            model = KEMA(n_neighbors=5, max_components=6).fit(
                [Xs, Xt[~held]], [ys.astype(str), yt[~held].astype(str)])
            out.append((model.transform(Xs, 0), model.transform(Xt[held], 1),
                        model.eigenvalues_, *model.alpha_))
        return out

    fresh = []
    for held in folds:  # each fit from an empty memo
        kema_module.clear_memo()
        model = KEMA(n_neighbors=5, max_components=6).fit(
            [Xs, Xt[~held]], [ys.astype(str), yt[~held].astype(str)])
        fresh.append((model.transform(Xs, 0), model.transform(Xt[held], 1),
                      model.eigenvalues_, *model.alpha_))
    kema_module.clear_memo()
    shared = fits()
    assert len(kema_module._MEMO) <= kema_module.MEMO_ENTRIES
    keys = [k[0] for k in kema_module._MEMO]
    assert keys.count("factor") >= 1 and keys.count("graph") >= 1
    for a, b in zip(fresh, shared, strict=True):
        for x, y in zip(a, b, strict=True):
            assert x.shape == y.shape and np.array_equal(x, y)
    # a source domain with different rows is not mistaken for the memoised one
    other = Xs.copy()
    other[0, 0] += 1e-9
    assert kema_module._digest(other) != kema_module._digest(Xs)
    kema_module.clear_memo()
