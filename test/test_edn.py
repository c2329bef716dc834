"""Tests of ikt_ros.projection.edn: the source -> target encoder-decoder network."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
import torch

from ikt_ros.errors import ConfigError, ModelError
from ikt_ros.projection.edn import EDN, pair_loss, pair_targets

SMALL = {"encoder": (16, 8), "code_size": 4, "decoder": (8, 16), "lr": 1e-2}


def _data(seed: int = 0, n_objects: int = 6, trials: int = 3):
    """Source (7 features, dB-like) and target (5 features, N-like) rows of the same objects."""
    rng = np.random.default_rng(seed)
    latent = rng.normal(size=(n_objects, 2))
    labels = np.repeat([f"obj-{i}" for i in range(n_objects)], trials)
    z = latent.repeat(trials, axis=0)
    Xs = np.tanh(z @ rng.normal(size=(2, 7))) * 30.0 - 60.0 + rng.normal(size=(len(z), 7))
    Xt = (z @ rng.normal(size=(2, 5))) * 10.0 + 0.5 * rng.normal(size=(len(z), 5))
    return Xs, labels, Xt, labels.copy()


def _materialised_mse(pred: torch.Tensor, ys, Xt, yt) -> torch.Tensor:
    """Mean squared error over the explicit product of equal-label pairs."""
    s_idx, t_idx = np.nonzero(np.asarray(ys)[:, None] == np.asarray(yt)[None, :])
    target = torch.as_tensor(Xt[t_idx], dtype=pred.dtype)
    return torch.mean((pred[torch.as_tensor(s_idx)] - target) ** 2)


@pytest.mark.parametrize("loss", ["mse", "rmse"])
def test_pairs_loss_equals_materialised_product_value_and_gradient(loss: str) -> None:
    rng = np.random.default_rng(3)
    # Unequal class sizes on both sides, a source class the target lacks, an unlabeled target.
    ys = np.array(["a", "a", "b", "c", "c", "c", "z"])
    yt = np.array(["c", "a", "b", "b", "c", "a", "a", "", "q"])
    Xt = rng.normal(size=(len(yt), 4)) * 3.0
    pred_np = rng.normal(size=(len(ys), 4))
    targets = pair_targets(ys, Xt, yt)
    assert targets.n_pairs == 2 * 3 + 1 * 2 + 3 * 2
    np.testing.assert_array_equal(targets.rows, [0, 1, 2, 3, 4, 5])

    pred_ref = torch.tensor(pred_np, dtype=torch.float64, requires_grad=True)
    ref = _materialised_mse(pred_ref, ys, Xt, yt)
    if loss == "rmse":
        ref = torch.sqrt(ref)
    ref.backward()

    pred = torch.tensor(pred_np, dtype=torch.float64, requires_grad=True)
    ours = pair_loss(
        pred[torch.as_tensor(targets.rows)],
        torch.as_tensor(targets.mean),
        torch.as_tensor(targets.weight),
        targets.constant,
        targets.n_pairs,
        loss,
    )
    ours.backward()
    assert ours.item() == pytest.approx(ref.item(), rel=1e-12)
    assert pred.grad is not None and pred_ref.grad is not None
    torch.testing.assert_close(pred.grad, pred_ref.grad, rtol=1e-10, atol=1e-12)
    assert pred.grad[6].abs().sum() == 0  # "z" has no partner


def test_fit_reduces_loss_and_generates_target_rows() -> None:
    Xs, ys, Xt, yt = _data()
    model = EDN(**SMALL, epochs=300).fit(Xs, ys, Xt, yt)
    curve = model.loss_curve_
    assert len(curve) == 300
    assert curve[-1] < 0.5 * curve[0]
    generated = model.transform(Xs)
    assert generated.shape == Xt.shape and generated.dtype == np.float64
    # In target units: closer to the target's object means than the target's overall mean is.
    means = {label: Xt[yt == label].mean(axis=0) for label in set(yt.tolist())}
    object_mean = np.stack([means[label] for label in ys])
    err = np.sqrt(np.mean((generated - object_mean) ** 2))
    baseline = np.sqrt(np.mean((Xt.mean(axis=0) - object_mean) ** 2))
    assert err < 0.5 * baseline


def test_standardize_off_trains_in_raw_units() -> None:
    Xs, ys, Xt, yt = _data()
    raw = EDN(**SMALL, epochs=5, standardize=False).fit(Xs, ys, Xt, yt)
    scaled = EDN(**SMALL, epochs=5).fit(Xs, ys, Xt, yt)
    np.testing.assert_array_equal(raw.source_scale_, np.ones(7))
    # The raw loss is in target units (tens), the standardised one in standard deviations (~1).
    assert raw.loss_curve_[0] > 5.0 > 2.0 > scaled.loss_curve_[0]


def test_same_seed_same_model_other_seed_other_model() -> None:
    Xs, ys, Xt, yt = _data()
    a = EDN(**SMALL, epochs=20, seed=4).fit(Xs, ys, Xt, yt)
    b = EDN(**SMALL, epochs=20, seed=4).fit(Xs, ys, Xt, yt)
    c = EDN(**SMALL, epochs=20, seed=5).fit(Xs, ys, Xt, yt)
    np.testing.assert_array_equal(a.transform(Xs), b.transform(Xs))
    assert a.loss_curve_ == b.loss_curve_
    assert not np.allclose(a.transform(Xs), c.transform(Xs))


def test_architecture_and_initialisation() -> None:
    Xs, ys, Xt, yt = _data()
    model = EDN(**{**SMALL, "lr": 1e-12}, epochs=1).fit(Xs, ys, Xt, yt)
    linear = [m for m in model.network_ if isinstance(m, torch.nn.Linear)]
    assert [(m.in_features, m.out_features) for m in linear] == [
        (7, 16), (16, 8), (8, 4), (4, 8), (8, 16), (16, 5)
    ]
    kinds = [type(m).__name__ for m in model.network_]
    assert kinds == ["Linear", "ELU", "Linear", "ELU", "Linear", "Linear", "ELU", "Linear",
                     "ELU", "Linear"]  # linear code (index 4) and linear output
    for m in linear:
        bound = np.sqrt(6.0 / (m.in_features + m.out_features))
        assert float(m.weight.detach().abs().max()) <= bound
        assert float(m.bias.detach().abs().max()) < 1e-9  # zero biases (one Adam step of 1e-12)


def test_to_arrays_round_trip_gives_identical_transform() -> None:
    Xs, ys, Xt, yt = _data()
    model = EDN(**SMALL, epochs=10).fit(Xs, ys, Xt, yt)
    arrays = model.to_arrays()
    params = json.loads(json.dumps(model.get_params()))
    assert all(v.dtype == np.float32 for k, v in arrays.items() if k.startswith("net."))
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    buffer.seek(0)
    with np.load(buffer, allow_pickle=False) as loaded:
        restored = EDN.from_arrays(dict(loaded), params)
    np.testing.assert_array_equal(restored.transform(Xs), model.transform(Xs))
    assert restored.loss_curve_ == model.loss_curve_
    assert restored.get_params() == model.get_params()
    with pytest.raises(ModelError, match="do not fit"):
        EDN.from_arrays(arrays, {**params, "code_size": 3})
    with pytest.raises(ModelError, match="missing key"):
        EDN.from_arrays({k: v for k, v in arrays.items() if k != "target_mean"}, params)


def test_misuse_raises() -> None:
    Xs, ys, Xt, yt = _data()
    with pytest.raises(ModelError, match="not fitted"):
        EDN().transform(Xs)
    with pytest.raises(ModelError, match="not fitted"):
        EDN().to_arrays()
    with pytest.raises(ModelError, match="no pairs"):
        EDN(**SMALL, epochs=1).fit(Xs, ys, Xt, np.full(len(yt), "other"))
    with pytest.raises(ModelError, match="y_source: expected shape"):
        EDN(**SMALL, epochs=1).fit(Xs, ys[:-1], Xt, yt)
    with pytest.raises(ModelError, match="labels must be strings"):
        EDN(**SMALL, epochs=1).fit(Xs, np.arange(len(ys)), Xt, yt)
    holed = Xs.copy()
    holed[2, 3] = np.nan
    with pytest.raises(ModelError, match="X_source: contains NaN"):
        EDN(**SMALL, epochs=1).fit(holed, ys, Xt, yt)
    model = EDN(**SMALL, epochs=1).fit(Xs, ys, Xt, yt)
    with pytest.raises(ModelError, match="fitted on 7 source features"):
        model.transform(Xt)
    for bad in ({"activation": "gelu"}, {"loss": "mae"}, {"device": "tpu"}, {"epochs": 0},
                {"encoder": (0,)}, {"lr": -1.0}, {"patience": -1}, {"validation": 1.0},
                {"check_every": 0}):
        with pytest.raises(ConfigError, match="EDN"):
            EDN(**{**SMALL, **bad}).fit(Xs, ys, Xt, yt)  # type: ignore[arg-type]


def test_auto_device_runs() -> None:
    Xs, ys, Xt, yt = _data()
    model = EDN(**SMALL, epochs=2, device="auto").fit(Xs, ys, Xt, yt)
    assert model.device_.type == ("cuda" if torch.cuda.is_available() else "cpu")
    assert np.all(np.isfinite(model.transform(Xs)))


def test_early_stopping_picks_epochs_on_held_out_objects_then_refits_on_all() -> None:
    # 12 objects; lr 1e-2 on a small net overfits the 10 training objects within a few hundred
    # steps, so the held-out objects' loss turns up long before 3000 steps.
    Xs, ys, Xt, yt = _data(seed=3, n_objects=12)
    stopped = EDN(**SMALL, epochs=3000, patience=60, check_every=5, seed=2).fit(Xs, ys, Xt, yt)
    assert stopped.get_params()["patience"] == 60
    curve = stopped.validation_curve_
    best = stopped.epochs_trained_
    assert 1 <= best < 3000
    # one check every 5 steps; the best check is at `best` steps, the run ended `patience` later
    assert curve[best // 5] == min(curve)
    assert len(curve) == best // 5 + 60 // 5 + 1
    assert len(stopped.loss_curve_) == best  # the refit on every object runs exactly `best`
    fixed = EDN(**SMALL, epochs=best, seed=2).fit(Xs, ys, Xt, yt)
    np.testing.assert_array_equal(stopped.transform(Xs), fixed.transform(Xs))
    assert fixed.validation_curve_ == [] and fixed.epochs_trained_ == best


def test_early_stopping_needs_two_shared_labels_else_trains_the_fixed_epochs() -> None:
    Xs, ys, Xt, yt = _data(n_objects=1)
    model = EDN(**SMALL, epochs=7, patience=5).fit(Xs, ys, Xt, yt)
    assert model.epochs_trained_ == 7 and model.validation_curve_ == []
    held = EDN(validation=0.5, seed=1)._held_out(ys[:0], yt[:0])
    assert held == frozenset()
    labels = np.array([f"o{i}" for i in range(10)])
    held = EDN(validation=0.2, seed=1)._held_out(labels, labels)
    assert len(held) == 2 and held == EDN(validation=0.2, seed=1)._held_out(labels, labels)
    assert held != EDN(validation=0.2, seed=2)._held_out(labels, labels)
