"""The belief's fusion weights: fitted, or the recognisers' own, chosen on held-out objects
(:mod:`ikt_ros.belief.weight_choice`, docs/belief.md session 8)."""

from __future__ import annotations

import numpy as np
import pytest

from ikt_ros.belief import learn
from ikt_ros.belief.blend import heldout_curve
from ikt_ros.belief.durations import behavior_durations
from ikt_ros.belief.fit import fit_weights
from ikt_ros.belief.learn import fit_belief
from ikt_ros.belief.tables import EpisodeTable, table_from_rows
from ikt_ros.belief.weight_choice import CHOOSE_BELOW, choose_weights, subset_accuracy
from ikt_ros.errors import ModelError

CLASSES = ("a", "b", "c")


def _table(n_objects: int, *, loud_noise: bool, seed: int = 0) -> EpisodeTable:
    """``n_objects`` x 3 trials. shake-audio is mildly right (0.6 on the true class);
    hold-audio is pure noise, confident (0.9 on a random class) when ``loud_noise``."""
    rng = np.random.default_rng(seed)
    labels = [CLASSES[i % 3] for i in range(n_objects) for _ in range(3)]
    objects = [f"o{i}" for i in range(n_objects) for _ in range(3)]
    trials = [t for _ in range(n_objects) for t in range(3)]
    y = np.asarray([CLASSES.index(v) for v in labels])
    n = len(y)
    shake = np.full((n, 3), 0.2)
    shake[np.arange(n), y] = 0.6
    hold = np.full((n, 3), 0.05 if loud_noise else 0.3)
    hold[np.arange(n), rng.integers(0, 3, n)] = 0.9 if loud_noise else 0.4
    return table_from_rows(CLASSES, labels, objects, trials,
                           {"shake-audio": shake, "hold-audio": hold})


def test_fitted_weights_win_when_the_recognisers_trust_a_confident_noisy_context() -> None:
    """Equal recogniser weights let the confident noise decide about half the episodes; the
    fitted weights drop it, and on 18 objects the held-out folds say so."""
    table = _table(18, loud_noise=True)
    choice = choose_weights(table, {"shake-audio": 0.5, "hold-audio": 0.5}, seed=0)
    assert choice.used == "fitted"
    assert choice.accuracy["fitted"] > choice.accuracy["recognisers"] + 20
    assert choice.weights["shake-audio"] > choice.weights["hold-audio"]
    assert choice.objects == 18 and "held-out" in choice.why


def test_from_twenty_objects_the_fitted_weights_are_kept_unchosen() -> None:
    """Even where the recognisers' weights would tie (they ignore the noise), 20+ objects keep
    the fitted ones without a choice (the real UR5 data, 76 objects, prefers them)."""
    table = _table(CHOOSE_BELOW, loud_noise=False)
    choice = choose_weights(table, {"shake-audio": 1.0, "hold-audio": 0.0}, seed=0)
    assert choice.used == "fitted" and choice.accuracy == {}
    assert f"from {CHOOSE_BELOW} on" in choice.why


def test_a_tie_keeps_the_recognisers_weights() -> None:
    """Recognisers that already ignore the noise are right on as many held-out episodes as the
    fitted weights (every subset with shake; the noise alone is a coin for both): the simpler
    set (nothing fitted on few objects) is kept, as given."""
    table = _table(6, loud_noise=False)
    rec = {"shake-audio": 1.0, "hold-audio": 0.0}
    choice = choose_weights(table, rec, seed=0)
    assert choice.accuracy["fitted"] == choice.accuracy["recognisers"]
    assert choice.used == "recognisers" and choice.weights == rec


def test_one_object_or_no_recogniser_weight_keeps_the_fitted_weights() -> None:
    one = _table(1, loud_noise=True)
    assert choose_weights(one, {"shake-audio": 1.0, "hold-audio": 0.0}).used == "fitted"
    table = _table(9, loud_noise=True)
    choice = choose_weights(table, {"shake-audio": 0.0, "hold-audio": 0.0})
    assert choice.used == "fitted" and "no context weight" in choice.why


def test_subset_accuracy_averages_the_behavior_subsets() -> None:
    table = _table(6, loud_noise=True)
    keys = sorted(table.log_p)
    shake_only = np.asarray([[0.0, 1.0]])  # keys sorted: hold-audio, shake-audio
    hold_only = np.asarray([[1.0, 0.0]])
    w = {"shake-audio": 1.0, "hold-audio": 1.0}
    assert subset_accuracy(table, w, shake_only, keys) == 1.0
    both = subset_accuracy(table, w, np.vstack([shake_only, hold_only]), keys)
    assert both == pytest.approx((1.0 + subset_accuracy(table, w, hold_only, keys)) / 2)


def test_fit_belief_records_the_choice_and_refuses_an_unknown_rule() -> None:
    table = _table(18, loud_noise=True)
    kw = dict(durations_s=behavior_durations(table.behaviors), durations_from="test",
              fallback_weights={"t": {"shake-audio": 0.5, "hold-audio": 0.5}})
    chosen = fit_belief({"t": table}, {"t": CLASSES}, weight_rule="chosen", **kw)
    record = chosen.info["weights_by_task"]["t"]
    assert chosen.info["weights"] == "chosen" and record["used"] == "fitted"
    assert set(record["held_out_accuracy"]) == {"fitted", "recognisers"}
    default = fit_belief({"t": table}, {"t": CLASSES}, **kw)  # what ikt train and evaluate get
    assert default.info["weights"] == "chosen" and "t" in default.info["weights_by_task"]
    fitted = fit_belief({"t": table}, {"t": CLASSES}, weight_rule="fitted", **kw)
    assert fitted.info["weights_by_task"] == {}
    assert (dict(fitted.fusion.tasks["t"].context_weights)
            == dict(chosen.fusion.tasks["t"].context_weights))
    tie = _table(6, loud_noise=False)
    kept = fit_belief({"t": tie}, {"t": CLASSES}, weight_rule="chosen",
                      **{**kw, "fallback_weights": {"t": {"shake-audio": 1.0,
                                                          "hold-audio": 0.0}}})
    assert dict(kept.fusion.tasks["t"].context_weights) == {"shake-audio": 1.0,
                                                             "hold-audio": 0.0}
    assert kept.info["weights_by_task"]["t"]["used"] == "recognisers"
    with pytest.raises(ModelError, match="weights rule"):
        fit_belief({"t": table}, {"t": CLASSES}, weight_rule="median", **kw)


def test_the_source_check_scores_each_candidate_with_the_weights_it_would_deploy() -> None:
    """The held-out curve fuses with ``weights_for``: the same episodes score 100 % with the
    informative context's weight and about chance without it."""
    table = _table(9, loud_noise=True)
    behaviors = table.behaviors
    _, right = heldout_curve(table, None, 0.0, behaviors,
                             weights_for=lambda t: {"shake-audio": 1.0, "hold-audio": 0.0})
    _, wrong = heldout_curve(table, None, 0.0, behaviors,
                             weights_for=lambda t: {"shake-audio": 0.0, "hold-audio": 1.0})
    assert right[-1] == 100.0 and wrong[-1] < 60.0


def test_fit_belief_checks_the_source_against_the_own_belief_it_would_deploy(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """With the recognisers' weights chosen for the target's own few objects, the source-mass
    check must score "own" with those (not the fitted ones), and with the same temperature
    prior: else a blend is compared with a weaker own than the one it replaces."""
    own, source = _table(6, loud_noise=False), _table(18, loud_noise=True, seed=3)
    rec = {"shake-audio": 1.0, "hold-audio": 0.0}
    kw = dict(durations_s=behavior_durations(own.behaviors), durations_from="test",
              fallback_weights={"t": rec}, temperature_prior=2.0)
    deployed = fit_belief({"t": own}, {"t": CLASSES}, **kw)  # target only: no check
    assert deployed.info["weights_by_task"]["t"]["used"] == "recognisers"
    seen: dict[str, object] = {}
    real = learn.choose_source_mass

    def spy(*args: object, **kwargs: object) -> object:
        seen.update(kwargs)
        return real(*args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(learn, "choose_source_mass", spy)
    fit_belief({"t": own}, {"t": CLASSES}, source_tables={"t": source}, **kw)
    weights_for = seen["weights_for"]
    assert callable(weights_for)
    assert dict(weights_for(own)) == dict(deployed.fusion.tasks["t"].context_weights) == rec
    assert seen["temperature_prior"] == 2.0
    assert dict(weights_for(own)) != fit_weights(own)


def test_the_fitted_weights_must_win_by_more_than_one_held_out_objects_worth(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """10 objects: a margin of 10 points. Held-out accuracies 30 % against 25 % keep the
    recognisers' weights; 36 % against 25 % keep the fitted ones."""
    from ikt_ros.belief import weight_choice

    table = _table(10, loud_noise=True)
    rec = {"shake-audio": 0.5, "hold-audio": 0.5}
    for fitted_accuracy, used in ((0.30, "recognisers"), (0.36, "fitted")):
        monkeypatch.setattr(weight_choice, "subset_accuracy",
                            lambda t, w, m, k, fa=fitted_accuracy: 0.25 if w == rec else fa)
        choice = weight_choice.choose_weights(table, rec, seed=0)
        assert choice.used == used, fitted_accuracy
        assert "10.0 points" in choice.why
