"""EDN: an encoder-decoder network that maps source-robot features to target-robot features.

METHOD.md ("Projections"): an MLP ``D_s -> 1000 -> 500 -> 250 -> 125 (linear code) -> 250 ->
500 -> 1000 -> D_t (linear)`` with ELU, Glorot-uniform weights and zero biases, trained full-batch
with Adam (lr 1e-4, 1000 epochs) on RMSE over *every* pair ``(source row s, target row t)`` with
equal labels (object names for object-identity correspondence, property classes for
object-property correspondence).

The pairs are never materialised. For a class ``c`` with target rows ``T_c`` (mean ``m_c``),
``sum_{t in T_c} |f(x_s) - x_t|^2 = n_t^c |f(x_s) - m_c|^2 + sum_{t in T_c} |x_t - m_c|^2``, so
the mean over the pairs ``P`` is

    MSE = (sum_s n_t^{c(s)} |f(x_s) - m_{c(s)}|^2 + sum_c n_s^c V_c) / (|P| D_t),

``V_c`` the target's within-class scatter: a weighted MSE against the class-mean target plus a
constant, with exactly the gradients of the full product. RMSE is its square root.

``standardize=True`` (the default) z-scores both sides with statistics of the rows given to
:meth:`EDN.fit` (source and target separately; a constant feature keeps scale 1) and
de-standardises the output. Raw features mix units: audio in dB (-85..0), effort (-1..3) and force
in Newtons (-86..17), so without it the loss is dominated by the few large-magnitude features and
Glorot-initialised ELU units saturate. The loss (and ``loss_curve_``) is then in target standard
deviations. ``standardize=False`` reproduces the original code.

This is the only module of ikt_ros that imports torch. Weights are initialised on the CPU from a
private ``torch.Generator`` seeded with ``seed`` (global torch RNG state is never touched), so the
same seed gives the same network on every device; on the CPU the same seed and thread count then
give bit-identical training. GPU runs are reproducible only as far as cuBLAS is (we do not flip
the process-wide ``torch.use_deterministic_algorithms`` switch).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import torch
from torch import nn

from ikt_ros.errors import ConfigError, ModelError

F64 = npt.NDArray[np.float64]

ACTIVATIONS: dict[str, type[nn.Module]] = {"elu": nn.ELU, "relu": nn.ReLU, "tanh": nn.Tanh}
"""Hidden-layer activations by name (the code and output layers are linear)."""

LOSSES: tuple[str, ...] = ("rmse", "mse")
"""Values of ``EDN(loss=...)``: root mean or mean squared error over all label-equal pairs."""

DEVICES: tuple[str, ...] = ("cpu", "cuda", "auto")
"""Values of ``EDN(device=...)``; ``auto`` is ``cuda`` when available, else ``cpu``."""


@dataclass(frozen=True)
class PairTargets:
    """The pairs loss reduced to per-source-row targets (see the module docstring).

    ``rows``: ``(p,)`` int64 indices of the source rows that have at least one equal-label target
    row; ``mean``: ``(p, D_t)`` float64 class-mean target of each; ``weight``: ``(p,)`` float64
    ``n_t^c``; ``constant``: ``sum_c n_s^c V_c``; ``n_pairs``: ``|P|``.
    """

    rows: npt.NDArray[np.int64]
    mean: F64
    weight: F64
    constant: float
    n_pairs: int


def pair_targets(
    y_source: npt.ArrayLike, X_target: npt.ArrayLike, y_target: npt.ArrayLike
) -> PairTargets:
    """Reduce the pairs ``{(s, t): y_source[s] == y_target[t]}`` to :class:`PairTargets`.

    ``y_source``: ``(n_s,)``; ``X_target``: ``(n_t, D_t)``; ``y_target``: ``(n_t,)``.
    Rows labeled ``""`` take no part. Raises :class:`ModelError` when no pair exists.
    """
    ys = np.asarray(y_source).astype(str)
    yt = np.asarray(y_target).astype(str)
    Xt = np.asarray(X_target, dtype=np.float64)
    labeled = yt != ""  # "" marks an unlabeled row, as in KEMA: it pairs with nothing
    Xt, yt = Xt[labeled], yt[labeled]
    if yt.shape[0] == 0:
        raise ModelError("EDN.fit: the target has no labeled row; no pairs")
    classes, codes_t = np.unique(yt, return_inverse=True)
    codes_t = codes_t.reshape(-1)
    count_t = np.bincount(codes_t, minlength=classes.shape[0]).astype(np.float64)
    sums = np.zeros((classes.shape[0], Xt.shape[1]))
    np.add.at(sums, codes_t, Xt)
    means = sums / count_t[:, None]
    scatter = np.zeros(classes.shape[0])
    np.add.at(scatter, codes_t, np.sum((Xt - means[codes_t]) ** 2, axis=1))  # V_c
    pos = np.searchsorted(classes, ys)
    pos = np.minimum(pos, classes.shape[0] - 1)
    matched = (classes[pos] == ys) & (ys != "")
    rows = np.flatnonzero(matched).astype(np.int64)
    if rows.shape[0] == 0:
        raise ModelError("EDN.fit: no source label occurs in the target labels; no pairs")
    c = pos[rows]
    weight = count_t[c]
    return PairTargets(
        rows=rows,
        mean=means[c],
        weight=weight,
        constant=float(scatter[c].sum()),
        n_pairs=int(weight.sum()),
    )


def pair_loss(
    pred: torch.Tensor,
    mean: torch.Tensor,
    weight: torch.Tensor,
    constant: float,
    n_pairs: int,
    loss: str = "rmse",
) -> torch.Tensor:
    """The mean (``"mse"``) or root mean (``"rmse"``) squared error over all pairs.

    ``pred``, ``mean``: ``(p, D_t)``; ``weight``: ``(p,)``; ``constant`` and ``n_pairs`` from
    :class:`PairTargets`. Equal in value and gradient to the loss over the materialised pairs.
    """
    scale = 1.0 / (n_pairs * pred.shape[1])
    mse = (torch.sum(weight * torch.sum((pred - mean) ** 2, dim=1)) + constant) * scale
    if loss == "mse":
        return mse
    return torch.sqrt(torch.clamp(mse, min=1e-30))  # clamp: finite gradient at a perfect fit


class EDN:
    """Source -> target feature generator, scikit-learn style (``__init__`` stores arguments).

    ``encoder``/``decoder``: hidden widths; ``code_size``: the linear code; ``activation``: a key
    of :data:`ACTIVATIONS`; ``lr``: Adam learning rate; ``epochs``: full-batch steps; ``seed``:
    initialisation seed; ``device``: one of :data:`DEVICES`; ``loss``: one of :data:`LOSSES`;
    ``standardize``: z-score inside (module docstring).

    Early stopping (``patience > 0``; 0 trains the fixed ``epochs`` of the paper): a seeded
    ``validation`` fraction of the labels (the objects, with object correspondence) is held out,
    the network is trained on the other labels' pairs with the loss of the held-out labels' pairs
    measured every ``check_every`` steps, and the run stops ``patience`` steps after that loss
    was last at its best (at most ``epochs``). The network is then trained again from the same
    initialisation on *every* pair for the best number of steps, so the result is exactly the
    fixed-epoch network of that length. Fewer than two labels shared by both sides: fixed epochs.

    Learned state: ``n_features_in_`` (``D_s``), ``n_features_out_`` (``D_t``), ``device_``,
    ``epochs_trained_`` (steps of the final network), ``validation_curve_`` (the held-out loss
    at each check; empty without early stopping), ``loss_curve_`` (the loss before each of the
    ``epochs_trained_`` steps, in standardised target units when ``standardize``), ``network_``
    (the torch module) and the scalers
    ``source_mean_``/``source_scale_`` ``(D_s,)``, ``target_mean_``/``target_scale_`` ``(D_t,)``.
    """

    def __init__(
        self,
        *,
        encoder: Sequence[int] = (1000, 500, 250),
        code_size: int = 125,
        decoder: Sequence[int] = (250, 500, 1000),
        activation: str = "elu",
        lr: float = 1e-4,
        epochs: int = 1000,
        seed: int = 0,
        device: str = "cpu",
        loss: str = "rmse",
        standardize: bool = True,
        patience: int = 0,
        validation: float = 0.2,
        check_every: int = 10,
    ) -> None:
        self.encoder = encoder
        self.code_size = code_size
        self.decoder = decoder
        self.activation = activation
        self.lr = lr
        self.epochs = epochs
        self.seed = seed
        self.device = device
        self.loss = loss
        self.standardize = standardize
        self.patience = patience
        self.validation = validation
        self.check_every = check_every

    def get_params(self) -> dict[str, Any]:
        """The constructor arguments as a JSON-able dict (widths as lists)."""
        return {
            "encoder": [int(w) for w in self.encoder],
            "code_size": int(self.code_size),
            "decoder": [int(w) for w in self.decoder],
            "activation": str(self.activation),
            "lr": float(self.lr),
            "epochs": int(self.epochs),
            "seed": int(self.seed),
            "device": str(self.device),
            "loss": str(self.loss),
            "standardize": bool(self.standardize),
            "patience": int(self.patience),
            "validation": float(self.validation),
            "check_every": int(self.check_every),
        }

    def fit(
        self,
        X_source: npt.ArrayLike,
        y_source: npt.ArrayLike,
        X_target: npt.ArrayLike,
        y_target: npt.ArrayLike,
    ) -> EDN:
        """Train on every equal-label pair of source ``(n_s, D_s)`` and target ``(n_t, D_t)`` rows.

        ``y_source`` ``(n_s,)`` and ``y_target`` ``(n_t,)`` are string labels. Source rows whose
        label the target lacks (and vice versa) take no part.
        """
        self._check_params()
        Xs = _as_matrix(X_source, "EDN.fit: X_source")
        Xt = _as_matrix(X_target, "EDN.fit: X_target")
        ys = _as_labels(y_source, Xs.shape[0], "EDN.fit: y_source")
        yt = _as_labels(y_target, Xt.shape[0], "EDN.fit: y_target")
        device = _resolve_device(self.device)
        self.source_mean_, self.source_scale_ = _scaler(Xs, self.standardize)
        self.target_mean_, self.target_scale_ = _scaler(Xt, self.standardize)
        Xs_z = (Xs - self.source_mean_) / self.source_scale_
        Xt_z = (Xt - self.target_mean_) / self.target_scale_
        epochs = int(self.epochs)
        self.validation_curve_ = []
        held = self._held_out(ys, yt) if self.patience else frozenset()
        if held:
            # Pick the number of steps on the other labels, judged on the held-out ones' pairs.
            is_held_s = np.isin(ys, list(held))
            is_held_t = np.isin(yt, list(held))
            fit_part = pair_targets(np.where(is_held_s, "", ys), Xt_z, np.where(is_held_t, "", yt))
            val_part = pair_targets(np.where(is_held_s, ys, ""), Xt_z, np.where(is_held_t, yt, ""))
            _, _, curve, best = self._train(Xs_z, fit_part, device, epochs, val_part)
            self.validation_curve_ = curve
            epochs = best
        self.epochs_trained_ = epochs
        targets = pair_targets(ys, Xt_z, yt)
        network, history, _, _ = self._train(Xs_z, targets, device, epochs, None)
        self.network_ = network.eval()
        self.device_ = device
        self.n_features_in_ = Xs.shape[1]
        self.n_features_out_ = Xt.shape[1]
        self.loss_curve_ = history
        return self

    def _held_out(self, ys: npt.NDArray[np.str_], yt: npt.NDArray[np.str_]) -> frozenset[str]:
        """Labels (objects, for object correspondence) held out to choose the epoch count.

        A seeded ``validation`` fraction (at least one) of the labels both sides share; empty
        (train the fixed ``epochs``) when fewer than two are shared.
        """
        shared = sorted(set(ys.tolist()) & set(yt.tolist()) - {""})
        if len(shared) < 2:
            return frozenset()
        n = min(len(shared) - 1, max(1, round(float(self.validation) * len(shared))))
        order = np.random.default_rng([int(self.seed), 16]).permutation(len(shared))
        return frozenset(shared[i] for i in order[:n])

    def _train(
        self, Xs_z: F64, targets: PairTargets, device: torch.device, epochs: int,
        val: PairTargets | None,
    ) -> tuple[nn.Sequential, list[float], list[float], int]:
        """Full-batch Adam from the seeded initialisation on ``targets`` (standardised rows).

        Without ``val``: ``epochs`` steps. With ``val``: the validation loss every
        ``check_every`` steps; stops ``patience`` steps after its best, or at ``epochs``.
        Returns the network, the training loss before each step, the validation curve and the
        best step count (``epochs`` without ``val``).
        """
        network = _build_network(Xs_z.shape[1], targets.mean.shape[1], self.get_params())
        generator = torch.Generator().manual_seed(int(self.seed))
        for module in network:
            if isinstance(module, nn.Linear):
                nn.init.xavier_uniform_(module.weight, generator=generator)
                nn.init.zeros_(module.bias)
        network.to(device)

        def tensor(a: npt.ArrayLike) -> torch.Tensor:
            return torch.as_tensor(np.asarray(a, dtype=np.float32), device=device)

        x = tensor(Xs_z[targets.rows])
        mean, weight = tensor(targets.mean), tensor(targets.weight)
        if val is not None:
            vx, vmean, vweight = tensor(Xs_z[val.rows]), tensor(val.mean), tensor(val.weight)
        optimizer = _adam(network, float(self.lr))
        history = torch.empty(epochs, device=device)
        curve: list[float] = []
        best, best_loss, every = epochs, float("inf"), int(self.check_every)
        done = 0
        for epoch in range(epochs):
            if val is not None and epoch % every == 0:
                with torch.no_grad():
                    v = float(pair_loss(network(vx), vmean, vweight, val.constant, val.n_pairs,
                                        self.loss))
                curve.append(v)
                if v < best_loss:
                    best, best_loss = epoch, v
                elif epoch - best >= int(self.patience):
                    break
            optimizer.zero_grad(set_to_none=True)
            value = pair_loss(
                network(x), mean, weight, targets.constant, targets.n_pairs, self.loss
            )
            value.backward()  # type: ignore[no-untyped-call]
            optimizer.step()
            history[epoch] = value.detach()
            done = epoch + 1
        if val is not None and done == epochs:  # ran to the end: judge the last step too
            with torch.no_grad():
                v = float(pair_loss(network(vx), vmean, vweight, val.constant, val.n_pairs,
                                    self.loss))
            curve.append(v)
            if v < best_loss:
                best = epochs
        return network, [float(v) for v in history[:done].cpu().tolist()], curve, max(best, 1)

    def transform(self, X_source: npt.ArrayLike) -> F64:
        """Generated target rows ``(n, D_t)`` float64 (target units) for ``X_source (n, D_s)``."""
        self._check_fitted()
        Xs = _as_matrix(X_source, "EDN.transform: X_source")
        if Xs.shape[1] != self.n_features_in_:
            raise ModelError(
                f"EDN.transform: fitted on {self.n_features_in_} source features, "
                f"X_source has {Xs.shape[1]}"
            )
        x = torch.as_tensor(
            ((Xs - self.source_mean_) / self.source_scale_).astype(np.float32), device=self.device_
        )
        with torch.inference_mode():
            z = self.network_(x).to(dtype=torch.float64).cpu().numpy()
        out: F64 = z * self.target_scale_ + self.target_mean_
        return out

    def to_arrays(self) -> dict[str, np.ndarray]:
        """The fitted state as numpy arrays, safetensors-ready (with :meth:`get_params`).

        ``net.<i>.weight`` ``(out, in)`` and ``net.<i>.bias`` ``(out,)`` float32 (``i``: index in
        the ``nn.Sequential``); ``source_mean``, ``source_scale``, ``target_mean``,
        ``target_scale`` and ``loss_curve`` float64.
        """
        self._check_fitted()
        out: dict[str, np.ndarray] = {
            f"net.{name}": value.detach().cpu().numpy().astype(np.float32)
            for name, value in self.network_.state_dict().items()
        }
        out["source_mean"] = self.source_mean_.copy()
        out["source_scale"] = self.source_scale_.copy()
        out["target_mean"] = self.target_mean_.copy()
        out["target_scale"] = self.target_scale_.copy()
        out["loss_curve"] = np.asarray(self.loss_curve_, dtype=np.float64)
        return out

    @classmethod
    def from_arrays(
        cls,
        arrays: Mapping[str, np.ndarray],
        params: Mapping[str, Any],
        *,
        device: str | None = None,
    ) -> EDN:
        """Rebuild a fitted EDN from :meth:`to_arrays` and :meth:`get_params` output.

        ``device`` overrides the stored one (a model trained on a GPU can run on a CPU).
        Raises :class:`ModelError` when the arrays do not fit the parameters.
        """
        try:
            model = cls(**dict(params))
            if device is not None:
                model.device = device
            model._check_params()
            source_mean = np.asarray(arrays["source_mean"], dtype=np.float64)
            source_scale = np.asarray(arrays["source_scale"], dtype=np.float64)
            target_mean = np.asarray(arrays["target_mean"], dtype=np.float64)
            target_scale = np.asarray(arrays["target_scale"], dtype=np.float64)
            curve = np.asarray(arrays.get("loss_curve", np.zeros(0)), dtype=np.float64)
        except TypeError as err:
            raise ModelError(f"EDN params: {err}") from err
        except KeyError as err:
            raise ModelError(f"EDN arrays: missing key {err}") from err
        if source_mean.ndim != 1 or target_mean.ndim != 1:
            raise ModelError("EDN arrays: scaler statistics must be 1-D")
        if source_scale.shape != source_mean.shape or target_scale.shape != target_mean.shape:
            raise ModelError("EDN arrays: scaler mean and scale shapes differ")
        network = _build_network(source_mean.shape[0], target_mean.shape[0], model.get_params())
        state = {
            key[len("net.") :]: torch.from_numpy(np.array(value, dtype=np.float32))
            for key, value in arrays.items()
            if key.startswith("net.")
        }
        try:
            network.load_state_dict(state, strict=True)
        except RuntimeError as err:
            raise ModelError(f"EDN arrays do not fit the parameters: {err}") from err
        model.device_ = _resolve_device(model.device)
        model.network_ = network.to(model.device_).eval()
        model.source_mean_, model.source_scale_ = source_mean, source_scale
        model.target_mean_, model.target_scale_ = target_mean, target_scale
        model.n_features_in_ = int(source_mean.shape[0])
        model.n_features_out_ = int(target_mean.shape[0])
        model.loss_curve_ = [float(v) for v in curve]
        model.epochs_trained_ = len(model.loss_curve_) or model.epochs
        model.validation_curve_ = []
        return model

    # -- internals -------------------------------------------------------------------------

    def _check_params(self) -> None:
        """Raise :class:`ConfigError` for any invalid hyper-parameter."""

        def is_int(v: object) -> bool:
            return isinstance(v, (int, np.integer)) and not isinstance(v, bool)

        widths = [*self.encoder, self.code_size, *self.decoder]
        if not all(is_int(w) and w >= 1 for w in widths):
            raise ConfigError(f"EDN layer widths {widths!r}: expected integers >= 1")
        if self.activation not in ACTIVATIONS:
            raise ConfigError(
                f"EDN activation={self.activation!r}: expected one of {sorted(ACTIVATIONS)}"
            )
        if not (isinstance(self.lr, (int, float)) and self.lr > 0):
            raise ConfigError(f"EDN lr={self.lr!r}: expected a number > 0")
        if not (is_int(self.epochs) and self.epochs >= 1):
            raise ConfigError(f"EDN epochs={self.epochs!r}: expected an int >= 1")
        if not is_int(self.seed):
            raise ConfigError(f"EDN seed={self.seed!r}: expected an int")
        if self.device not in DEVICES:
            raise ConfigError(f"EDN device={self.device!r}: expected one of {DEVICES}")
        if self.loss not in LOSSES:
            raise ConfigError(f"EDN loss={self.loss!r}: expected one of {LOSSES}")
        if not isinstance(self.standardize, bool):
            raise ConfigError(f"EDN standardize={self.standardize!r}: expected a bool")
        if not (is_int(self.patience) and self.patience >= 0):
            raise ConfigError(f"EDN patience={self.patience!r}: expected an int >= 0")
        if not (isinstance(self.validation, (int, float)) and 0 < self.validation < 1):
            raise ConfigError(f"EDN validation={self.validation!r}: expected a fraction in (0, 1)")
        if not (is_int(self.check_every) and self.check_every >= 1):
            raise ConfigError(f"EDN check_every={self.check_every!r}: expected an int >= 1")

    def _check_fitted(self) -> None:
        if not hasattr(self, "network_"):
            raise ModelError("EDN is not fitted: call fit() or from_arrays() first")

    # Set by fit() / from_arrays(); declared for mypy.
    network_: nn.Sequential
    device_: torch.device
    n_features_in_: int
    n_features_out_: int
    loss_curve_: list[float]
    epochs_trained_: int
    validation_curve_: list[float]
    source_mean_: F64
    source_scale_: F64
    target_mean_: F64
    target_scale_: F64


def _build_network(n_in: int, n_out: int, params: Mapping[str, Any]) -> nn.Sequential:
    """``n_in -> encoder -> code (linear) -> decoder -> n_out (linear)``, an ``nn.Sequential``."""
    activation = ACTIVATIONS[params["activation"]]
    layers: list[nn.Module] = []
    width = n_in
    for size in params["encoder"]:
        layers += [nn.Linear(width, size), activation()]
        width = size
    layers.append(nn.Linear(width, params["code_size"]))  # the linear code
    width = params["code_size"]
    for size in params["decoder"]:
        layers += [nn.Linear(width, size), activation()]
        width = size
    layers.append(nn.Linear(width, n_out))  # linear output of the target's width
    return nn.Sequential(*layers)


def _resolve_device(name: str) -> torch.device:
    """``cpu``/``cuda``/``auto`` as a torch device; ``cuda`` without a GPU is a ConfigError."""
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda" and not torch.cuda.is_available():
        raise ConfigError("EDN device='cuda' but torch sees no CUDA device")
    return torch.device(name)


def _scaler(X: F64, standardize: bool) -> tuple[F64, F64]:
    """Per-feature mean and population std ``(D,)`` (std 0 -> 1); identity when not used."""
    if not standardize:
        return np.zeros(X.shape[1]), np.ones(X.shape[1])
    std = X.std(axis=0)
    return X.mean(axis=0), np.where(std > 0.0, std, 1.0)


def _as_matrix(X: npt.ArrayLike, what: str) -> F64:
    """``X`` as a finite 2-D float64 array with rows, or :class:`ModelError` naming ``what``."""
    try:
        X64 = np.asarray(X, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ModelError(f"{what}: not numeric: {err}") from err
    if X64.ndim != 2 or X64.shape[0] == 0 or X64.shape[1] == 0:
        raise ModelError(f"{what}: expected a non-empty 2-D array (n, D), got {X64.shape}")
    if not np.all(np.isfinite(X64)):
        raise ModelError(f"{what}: contains NaN or infinity")
    return X64


def _as_labels(y: npt.ArrayLike, n: int, what: str) -> npt.NDArray[np.str_]:
    """``y`` as a ``(n,)`` string array, or :class:`ModelError` naming ``what``."""
    arr = np.asarray(y)
    if arr.shape != (n,):
        raise ModelError(f"{what}: expected shape ({n},), got {arr.shape}")
    if not (arr.dtype.kind == "U" or all(isinstance(v, str) for v in arr.tolist())):
        raise ModelError(f"{what}: labels must be strings")
    return arr.astype(str)


def _adam(network: nn.Module, lr: float) -> torch.optim.Optimizer:
    """Adam, fused into one kernel where torch supports it (about 2x faster per epoch here)."""
    try:
        return torch.optim.Adam(network.parameters(), lr=lr, fused=True)
    except (RuntimeError, TypeError, ValueError):  # older torch or an unsupported device
        return torch.optim.Adam(network.parameters(), lr=lr)


def set_torch_threads(n: int) -> None:
    """Limit torch's intra-op threads (one per worker when evaluation units run in parallel)."""
    if n >= 1 and torch.get_num_threads() != n:
        torch.set_num_threads(n)
