"""The gated method: the gate's decision rule, the gated model, its bundle and its report."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import synthetic_dataset

from ikt_ros.bundle import build_bundle, load_bundle
from ikt_ros.cli import main
from ikt_ros.dataset import FeatureDataset
from ikt_ros.errors import ConfigError, EvaluationError, ModelError
from ikt_ros.evaluation.folds import make_folds
from ikt_ros.evaluation.property import run_property_protocol
from ikt_ros.evaluation.setup import EvalSetup, resolve_pairs
from ikt_ros.gating.gate import (
    GATE_DEFAULTS,
    GateDecision,
    GateEvidence,
    decide,
    pool,
    simplex_grid,
)
from ikt_ros.gating.model import GatedModel
from ikt_ros.records import Context
from ikt_ros.transfer import TransferOptions, train_transfer

UNIFORM = {"shrink": 4.0, "prior_kema": 1.0, "alpha": 0.0}
"""Light shrinkage, no significance guard: the evidence alone moves the weights."""


def _evidence(good: str, n_objects: int = 8, rows: int = 5, source_kema: float = 0.8,
              seed: int = 0) -> GateEvidence:
    """Four classes, two objects per class; ``good`` is confidently right, the other noise."""
    rng = np.random.default_rng(seed)
    y = np.repeat(np.arange(n_objects) % 4, rows)
    groups = np.repeat(np.array([f"o{i}" for i in range(n_objects)]), rows)
    sharp = np.full((len(y), 4), 0.02)
    sharp[np.arange(len(y)), y] = 0.94
    noise = rng.dirichlet(np.ones(4), size=len(y))
    proba = {m: (sharp if m == good else noise) for m in ("baseline", "kema")}
    return GateEvidence(proba=proba, y=y, groups=groups, source_accuracy={"kema": source_kema})


def test_simplex_grid_covers_the_simplex() -> None:
    grid = simplex_grid(3, 0.25)
    assert grid.shape == (15, 3)  # C(4 + 2, 2)
    assert np.allclose(grid.sum(axis=1), 1.0)
    assert (grid >= 0).all()


@pytest.mark.parametrize("good", ["baseline", "kema"])
def test_gate_follows_the_out_of_fold_evidence(good: str) -> None:
    decision = decide(_evidence(good), UNIFORM)
    other = "kema" if good == "baseline" else "baseline"
    assert decision.weights[good] > 0.75 > decision.weights[other]
    assert decision.method == good
    assert sum(decision.weights.values()) == pytest.approx(1.0)
    assert decision.evidence["valid_objects"] == 8
    assert decision.evidence[f"oof_accuracy_{good}"] == 1.0
    assert "prefers" in decision.why
    # with more objects of evidence the prior matters less
    more = decide(_evidence(good, n_objects=32), UNIFORM)
    assert more.weights[good] > decision.weights[good]


def test_gate_without_class_mates_falls_back_to_the_prior() -> None:
    ev = _evidence("kema", n_objects=4)  # one object per class: no row is valid for all
    baseline = ev.proba["baseline"].copy()
    baseline[np.arange(len(ev.y)), ev.y] = 0.0  # the target-only recogniser never knew it
    ev = GateEvidence(proba={"baseline": baseline, "kema": ev.proba["kema"]}, y=ev.y,
                      groups=ev.groups, source_accuracy=ev.source_accuracy)
    decision = decide(ev, UNIFORM)
    assert decision.weights == {"baseline": 0.5, "kema": 0.5}
    assert decision.method == "mix"
    assert "prior only" in decision.why
    # the old linear prior leaned on KEMA two to one; the log pool's prior is even
    old = decide(ev, {"log_pool": 0.0, "prior_kema": 2.0, "shrink": 16.0})
    assert old.weights == pytest.approx({"baseline": 1 / 3, "kema": 2 / 3})
    assert old.pool == "linear"
    assert decide(ev).weights == pytest.approx({"baseline": 0.5, "kema": 0.5})
    assert decide(ev).pool == "log"


def _uncovered_evidence(n_classes: int, n_objects: int) -> GateEvidence:
    """One object per class for the first ``n_objects`` of ``n_classes`` classes (no
    class-mates); the baseline never knew a held-out object's class out of fold."""
    rows = 4
    y = np.repeat(np.arange(n_objects), rows)
    groups = np.repeat(np.array([f"o{i}" for i in range(n_objects)]), rows)
    kema = np.full((len(y), n_classes), 0.5 / (n_classes - 1))
    kema[np.arange(len(y)), y] = 0.5
    baseline = np.full((len(y), n_classes), 0.0)
    baseline[:, :n_objects] = 1.0 / (n_objects - 1)
    baseline[np.arange(len(y)), y] = 0.0
    return GateEvidence(proba={"baseline": baseline, "kema": kema}, y=y, groups=groups,
                        source_accuracy={"kema": 0.6}, chance=1 / n_classes)


@pytest.mark.parametrize(("n_objects", "share"), [(4, 0.5 * 4 / 7), (6, 0.5 * 6 / 7),
                                                  (7, 0.5)])
def test_the_baseline_prior_shrinks_with_the_classes_its_objects_miss(
        n_objects: int, share: float) -> None:
    ev = _uncovered_evidence(7, n_objects)
    decision = decide(ev)
    assert "prior only" in decision.why
    assert decision.weights["baseline"] == pytest.approx(share)
    assert decision.weights["kema"] == pytest.approx(1 - share)
    assert decision.evidence["class_coverage"] == pytest.approx(n_objects / 7, abs=1e-4)
    if n_objects < 7:
        assert f"hold {n_objects} of 7 classes" in decision.why
    else:
        assert "classes" not in decision.why
    # round 4's prior (coverage_prior 0) is 1:1 whatever the coverage
    assert decide(ev, {"coverage_prior": 0.0}).weights == pytest.approx(
        {"baseline": 0.5, "kema": 0.5})


def test_the_coverage_prior_keeps_a_dropped_source_dropped() -> None:
    ev = _uncovered_evidence(7, 4)
    ev = GateEvidence(proba=ev.proba, y=ev.y, groups=ev.groups,
                      source_accuracy={"kema": 0.1}, chance=ev.chance)  # below chance 1/7
    assert decide(ev).weights == {"baseline": 1.0, "kema": 0.0}


def test_a_source_that_knows_nothing_leaves_the_prior() -> None:
    ev = _evidence("kema", n_objects=4, source_kema=0.2)  # chance is 0.25
    baseline = ev.proba["baseline"].copy()
    baseline[np.arange(len(ev.y)), ev.y] = 0.0
    ev = GateEvidence(proba={"baseline": baseline, "kema": ev.proba["kema"]}, y=ev.y,
                      groups=ev.groups, source_accuracy=ev.source_accuracy)
    decision = decide(ev)
    assert decision.weights == {"baseline": 1.0, "kema": 0.0}
    assert "dropped" in decision.why


def test_decision_json_round_trip() -> None:
    d = decide(_evidence("kema"))
    back = GateDecision.from_dict(json.loads(json.dumps(d.to_dict())))
    assert back.weights == pytest.approx(d.weights, abs=1e-4)
    assert back.method == d.method and back.why == d.why and back.pool == "log"
    # a decision of the linear-only version (no "pool" key) stays linear
    legacy = {k: v for k, v in d.to_dict().items() if k != "pool"}
    assert GateDecision.from_dict(legacy).pool == "linear"
    with pytest.raises(ModelError, match="pool 'max'"):
        GateDecision.from_dict({**d.to_dict(), "pool": "max"})


def _significance_evidence(kema_right: float, n_objects: int, seed: int = 0) -> GateEvidence:
    """Two objects per class; the baseline is fairly sure and right, KEMA right on a fraction
    ``kema_right`` of the objects (sure of a wrong class on the others)."""
    rng = np.random.default_rng(seed)
    rows = 5
    y = np.repeat(np.arange(n_objects) % 4, rows)
    groups = np.repeat(np.array([f"o{i}" for i in range(n_objects)]), rows)
    base = np.full((len(y), 4), 0.1)
    base[np.arange(len(y)), y] = 0.7
    wrong = np.repeat(rng.random(n_objects) >= kema_right, rows)
    guess = np.where(wrong, (y + 1) % 4, y)
    kema = np.full((len(y), 4), 0.01)
    kema[np.arange(len(y)), guess] = 0.97
    return GateEvidence(proba={"baseline": base, "kema": kema}, y=y, groups=groups,
                        source_accuracy={"kema": 0.8})


def test_transfer_significantly_worse_on_the_target_gives_the_baseline() -> None:
    """The guard: the target's own objects show the pooled recogniser worse than the
    baseline with p < alpha, so the baseline alone is used."""
    decision = decide(_significance_evidence(kema_right=0.0, n_objects=8))
    assert decision.weights == {"baseline": 1.0, "kema": 0.0}
    assert decision.method == "baseline"
    assert decision.evidence["p_worse_than_baseline"] < GATE_DEFAULTS["alpha"]
    assert "baseline only" in decision.why
    # without the guard the heavy shrinkage keeps KEMA in
    unguarded = decide(_significance_evidence(kema_right=0.0, n_objects=8), {"alpha": 0.0})
    assert unguarded.weights["kema"] > 0.3


def test_weak_evidence_does_not_trip_the_guard() -> None:
    """Too few objects to test, or a gain whose sign the objects do not settle: the prior
    (shrunk evidence) stays, nothing jumps to either side."""
    no_skill = {"skill_slope": 0.0}  # the guard alone (the skill rule: tests below)
    few = decide(_significance_evidence(kema_right=0.0, n_objects=3), no_skill)
    assert "p_worse_than_baseline" not in few.evidence
    assert 0.3 < few.weights["kema"] < 0.7
    mixed = decide(_significance_evidence(kema_right=0.5, n_objects=8, seed=3), no_skill)
    assert mixed.evidence["p_worse_than_baseline"] >= GATE_DEFAULTS["alpha"]
    assert 0.3 < mixed.weights["kema"] < 0.7
    # with the skill rule the baseline, right on its own held-out objects, leads; no jump
    # to the baseline alone
    led = decide(_significance_evidence(kema_right=0.0, n_objects=3))
    assert led.weights["baseline"] == pytest.approx(GATE_DEFAULTS["skill_max"])


def _leaky_evidence(baseline_right: float, n_pairs: int = 2, singletons: int = 2,
                    seed: int = 0) -> GateEvidence:
    """The simulated effort pairs at 6 objects: ``n_pairs`` classes with two objects, the rest
    single. KEMA is sure and right on every row out of fold (its alignment saw the held-out
    objects' labels); the baseline is fairly sure, right on ``baseline_right`` of its rows
    (wrong: a random other class)."""
    rng = np.random.default_rng(seed)
    rows = 5
    labels = [c for c in range(n_pairs) for _ in range(2)]
    labels += list(range(n_pairs, n_pairs + singletons))
    y = np.repeat(np.array(labels), rows)
    groups = np.repeat(np.array([f"o{i}" for i in range(len(labels))]), rows)
    wrong = rng.random(len(y)) >= baseline_right
    guess = np.where(wrong, (y + rng.integers(1, 4, len(y))) % 4, y)
    base = np.full((len(y), 4), 0.1)
    base[np.arange(len(y)), guess] = 0.7
    single = np.isin(groups, [f"o{i}" for i in range(2 * n_pairs, len(labels))])
    base[single, y[single]] = 0.0  # alone in its class: never known out of fold
    base /= base.sum(axis=1, keepdims=True)
    kema = np.full((len(y), 4), 0.02)
    kema[np.arange(len(y)), y] = 0.94
    return GateEvidence(proba={"baseline": base, "kema": kema}, y=y, groups=groups,
                        source_accuracy={"kema": 0.85})


def test_a_skilled_baseline_with_thin_evidence_takes_the_lead() -> None:
    """Round 4: the baseline right on its own held-out objects (honest evidence) leads at
    the skill cap although KEMA's (optimistic) out-of-fold evidence is better, and the pooled
    answer follows the baseline where the two disagree with equal confidence."""
    ev = _leaky_evidence(baseline_right=1.0)
    decision = decide(ev)
    assert decision.weights["baseline"] == pytest.approx(GATE_DEFAULTS["skill_max"])
    assert decision.method == "mix"
    assert decision.evidence["baseline_oof_skill"] > 0.5
    assert "out-of-fold skill" in decision.why and "optimistic" in decision.why
    # round 2 (no skill rule) follows KEMA's leaky evidence
    assert decide(ev, {"skill_slope": 0.0}).weights["baseline"] <= 0.5
    disagree = {"baseline": np.array([[0.7, 0.1, 0.1, 0.1]]),
                "kema": np.array([[0.1, 0.7, 0.1, 0.1]])}
    assert np.argmax(pool(decision.weights, disagree, decision.pool)) == 0


def test_a_baseline_at_chance_keeps_transfer_weight() -> None:
    """A baseline no better than chance on its held-out objects (within one standard error),
    or evidence from more than ``skill_objects`` objects: the rule leaves round 2's weights,
    so transfer keeps its share."""
    for seed in range(3):
        ev = _leaky_evidence(baseline_right=0.25, seed=seed)
        decision = decide(ev)
        assert decision.weights == decide(ev, {"skill_slope": 0.0}).weights
        assert decision.weights["kema"] >= 0.5
        assert "skill_floor" not in decision.evidence
    many = _leaky_evidence(baseline_right=1.0, n_pairs=4, singletons=0)  # 8 objects: applies
    assert decide(many).weights["baseline"] == pytest.approx(GATE_DEFAULTS["skill_max"])
    ev = _significance_evidence(kema_right=1.0, n_objects=12)  # 12 objects with a class-mate
    assert decide(ev).weights == decide(ev, {"skill_slope": 0.0}).weights


def test_a_source_at_chance_with_no_target_evidence_gives_the_baseline() -> None:
    """Weak evidence for transfer on both sides (no target object with a class-mate, a source
    recogniser at chance): the gate answers the baseline alone, whatever the pool."""
    ev = _significance_evidence(kema_right=1.0, n_objects=4)
    base = ev.proba["baseline"].copy()
    base[np.arange(len(ev.y)), ev.y] = 0.0  # one object per class: never known out of fold
    ev = GateEvidence(proba={"baseline": base, "kema": ev.proba["kema"]}, y=ev.y,
                      groups=ev.groups, source_accuracy={"kema": 0.25})
    for params in ({}, {"log_pool": 0.0}):
        assert decide(ev, params).weights == {"baseline": 1.0, "kema": 0.0}


def test_log_pool_is_a_weighted_product_of_experts() -> None:
    base = np.array([[0.6, 0.3, 0.1], [0.5, 0.5, 0.0]])
    kema = np.array([[0.1, 0.8, 0.1], [0.05, 0.05, 0.9]])
    p = pool({"baseline": 0.5, "kema": 0.5}, {"baseline": base, "kema": kema}, "log")
    assert np.allclose(p.sum(axis=1), 1.0)
    geo = np.sqrt(base[0] * kema[0])
    assert np.allclose(p[0], geo / geo.sum())
    # the linear mix follows the sharp candidate where the product does not
    sharp = np.array([[0.02, 0.96, 0.02]])
    soft = np.array([[0.5, 0.3, 0.2]])
    pair = {"baseline": soft, "kema": sharp}
    assert np.argmax(pool({"baseline": 0.6, "kema": 0.4}, pair, "linear")) == 1
    assert np.argmax(pool({"baseline": 0.6, "kema": 0.4}, pair, "log")) == 1
    # row 2: the baseline has never seen class 2 (probability 0): no opinion, not a veto,
    # so KEMA can still name it
    assert np.argmax(p[1]) == 2
    assert np.allclose(pool({"baseline": 1.0}, {"baseline": base}, "log")[0], base[0])
    lin = pool({"baseline": 0.25, "kema": 0.75}, {"baseline": base, "kema": kema}, "linear")
    assert np.allclose(lin, 0.25 * base + 0.75 * kema)
    with pytest.raises(ModelError, match="every weight is 0"):
        pool({"baseline": 0.0}, {"baseline": base}, "log")


@pytest.fixture(scope="module")
def robots() -> tuple[FeatureDataset, FeatureDataset]:
    source = synthetic_dataset("src", objects=60, behaviors=("hold",), joints=4, seed=1,
                               mixing_seed=11)
    target = synthetic_dataset("tgt", objects=60, behaviors=("hold",), joints=3, seed=2,
                               mixing_seed=22)
    return source, target


def test_gated_model_mixes_its_candidates(robots: tuple[FeatureDataset, FeatureDataset]) -> None:
    source, target = robots
    pairs = [(c, c) for c in target.contexts("tgt")]
    model = train_transfer(TransferOptions(method="gated", augment=2), target, "tgt",
                           target.objects("tgt")[:10], pairs, source=source, source_robot="src",
                           source_objects=source.objects("src")[10:])
    assert isinstance(model, GatedModel)
    assert set(model.components) == {"baseline", "kema"}
    assert set(model.gates) == {c.key for _, c in pairs}
    assert sum(model.context_weights.values()) == pytest.approx(1.0)
    key = "hold-force"
    X = target.block("tgt", Context("hold", "force")).X[:30]
    gate = model.gates[key]
    assert gate.pool == "log"
    logs = sum(w * np.log(model._mapped(model.components[m], key, X))
               for m, w in gate.weights.items() if w > 0)
    expected = np.exp(logs - logs.max(axis=1, keepdims=True))
    expected /= expected.sum(axis=1, keepdims=True)
    assert np.allclose(model.context_proba(key, X), expected)
    p = model.predict_proba({c.key: target.block("tgt", c).X[:30] for _, c in pairs})
    assert p.shape == (30, len(model.classes)) and np.allclose(p.sum(axis=1), 1.0)


def test_the_gate_never_sees_test_objects(robots: tuple[FeatureDataset, FeatureDataset]) -> None:
    """The same training objects give the same gate whether or not the dataset also holds other
    (test) objects: nothing of theirs enters the decision."""
    source, target = robots
    train = target.objects("tgt")[:12]
    pairs = [(Context("hold", "force"), Context("hold", "effort"))]
    kwargs = {"source": source, "source_robot": "src", "source_objects": source.objects("src")}
    a = train_transfer(TransferOptions(method="gated"), target, "tgt", train, pairs, **kwargs)
    keep = FeatureDataset()
    keep.add_robot("tgt", target.feature_config("tgt"))
    for ctx in target.contexts("tgt"):
        block = target.block("tgt", ctx)
        mask = np.isin(block.objects, train)
        keep.add("tgt", ctx, block.X[mask], block.objects[mask], block.trials[mask])
    assert len(keep.objects("tgt")) == 12 < len(target.objects("tgt"))
    b = train_transfer(TransferOptions(method="gated"), keep, "tgt", train, pairs, **kwargs)
    assert isinstance(a, GatedModel) and isinstance(b, GatedModel)
    assert a.gates["hold-effort"].to_dict() == b.gates["hold-effort"].to_dict()


def test_gate_methods_are_validated() -> None:
    with pytest.raises(ConfigError, match="gate methods"):
        TransferOptions(method="gated", gate_methods=("baseline", "svm"))
    with pytest.raises(ConfigError, match="gate methods"):
        TransferOptions(method="gated", gate_methods=())


def test_gated_report_names_the_gate_per_context(
    robots: tuple[FeatureDataset, FeatureDataset]
) -> None:
    source, target = robots
    pairs = resolve_pairs(target, "tgt", source, "src", "hold-force", "hold-force")
    setup = EvalSetup(target=target, target_robot="tgt", task="weight", pairs=pairs,
                      source=source, source_robot="src")
    folds = make_folds(target.objects("tgt"), "weight", n_folds=2, seed=0)
    report = run_property_protocol(setup, ["baseline", "gated"], folds, [4, 8], progress=False)
    entry = report["methods"]["gated"]["8"]
    assert set(entry["components"]) == {"baseline", "kema"}
    # the gated unit's own baseline is the baseline method, trained on the same rows
    assert entry["components"]["baseline"]["mean"] == pytest.approx(
        report["methods"]["baseline"]["8"]["mean"])
    gate = entry["gates"][folds[0].name]["hold-force"]
    assert set(gate) == {"method", "weights", "pool", "why", "evidence"}
    assert sum(gate["weights"].values()) == pytest.approx(1.0, abs=1e-3)
    with pytest.raises(EvaluationError, match="gate-methods"):
        EvalSetup(target=target, target_robot="tgt", task="weight", pairs=pairs, source=source,
                  source_robot="src", gate_methods=("svm",)).check(("gated",))


def test_train_gated_bundle_reports_its_gates(
    robots: tuple[FeatureDataset, FeatureDataset], tmp_path: Path,
    capsys: pytest.CaptureFixture[str]
) -> None:
    source, target = robots
    src, tgt = tmp_path / "src", tmp_path / "tgt"
    source.save(src)
    target.save(tgt)
    out = tmp_path / "bundle"
    rc = main(["train", "--target", str(tgt), "--source", str(src), "--method", "gated",
               "--task", "weight", "--target-objects", "8", "-o", str(out)])
    assert rc == 0
    manifest = json.loads((out / "manifest.json").read_text())
    # 8 objects of a balanced order: two of each weight, every class testable, no note
    assert manifest["class_support"]["weight"]["single"] == []
    assert "out-of-fold evidence tests" not in capsys.readouterr().out
    assert manifest["method"] == "gated" and manifest["gate_methods"] == ["baseline", "kema"]
    for ctx in manifest["tasks"]["weight"]["contexts"].values():
        assert ctx["projection"] == "gated"
        assert ctx["gate"]["method"] in ("baseline", "kema", "mix")
        assert ctx["gate"]["why"]
    bundle = load_bundle(out)
    x = {"force": target.block("tgt", Context("hold", "force")).X[0]}
    assert bundle.predict("hold", x)["weight"].label in bundle.models["weight"].classes
    again = build_bundle(bundle.models, target_robot="tgt",
                         target_config=target.feature_config("tgt"), source_robot="src",
                         source_config=source.feature_config("src"),
                         target_objects=manifest["target_objects"])
    assert again.manifest["tasks"]["weight"]["contexts"].keys() == \
        manifest["tasks"]["weight"]["contexts"].keys()


def test_a_target_missing_classes_gives_its_baseline_less_prior(
    robots: tuple[FeatureDataset, FeatureDataset], tmp_path: Path,
    capsys: pytest.CaptureFixture[str]
) -> None:
    """End to end through ``ikt train``: 4 contents objects hold 4 of the task's classes, so
    each context's gate records the coverage and, where the prior decides, scales the
    baseline's half by it; the manifest and a note say no class could be tested."""
    source, target = robots
    src, tgt = tmp_path / "src", tmp_path / "tgt"
    source.save(src)
    target.save(tgt)
    out = tmp_path / "bundle"
    assert main(["train", "--target", str(tgt), "--source", str(src), "--method", "gated",
                 "--task", "content", "--target-objects", "4", "-o", str(out)]) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    n_classes = len(load_bundle(out).models["content"].classes)
    assert n_classes > 4
    support = manifest["class_support"]["content"]
    assert len(support["single"]) == 4 and len(support["absent"]) == n_classes - 4
    printed = capsys.readouterr().out
    assert f"note: content: out-of-fold evidence tests 0 of {n_classes} classes" in printed
    # the source's unexplored objects of those classes are named as what to explore next
    assert "Candidates: " in printed.split("note: content:")[1]
    for ctx in manifest["tasks"]["content"]["contexts"].values():
        gate = ctx["gate"]
        coverage = gate["evidence"]["class_coverage"]
        assert coverage == pytest.approx(4 / n_classes, abs=1e-4)
        assert f"hold 4 of {n_classes} classes" in gate["why"]
        if "prior only" in gate["why"]:
            assert gate["weights"]["baseline"] == pytest.approx(0.5 * coverage, abs=1e-4)
        assert gate["weights"]["baseline"] < 0.5


def test_evaluate_cli_reports_gates_and_candidates(
    robots: tuple[FeatureDataset, FeatureDataset], tmp_path: Path,
    capsys: pytest.CaptureFixture[str]
) -> None:
    source, target = robots
    source.save(tmp_path / "src")
    target.save(tmp_path / "tgt")
    out = tmp_path / "r.json"
    rc = main(["evaluate", "--target", str(tmp_path / "tgt"), "--source", str(tmp_path / "src"),
               "--task", "weight", "--methods", "gated", "--source-context", "hold-force",
               "--target-context", "hold-effort", "--counts", "6", "--repeats", "2",
               "--jobs", "1", "--quiet", "--json", str(out)])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "gated:baseline" in printed and "gated:kema" in printed
    report = json.loads(out.read_text())
    gates = report["methods"]["gated"]["6"]["gates"]
    assert len(gates) == 2
    assert all(set(g["hold-effort"]) == {"method", "weights", "pool", "why", "evidence"}
               for g in gates.values())
    bad = main(["evaluate", "--target", str(tmp_path / "tgt"), "--source", str(tmp_path / "src"),
                "--task", "weight", "--methods", "gated", "--gate-methods", "kema,svm",
                "--counts", "6", "--repeats", "2", "--quiet", "--json",
                str(tmp_path / "bad.json")])
    assert bad != 0
    assert "gate-methods" in capsys.readouterr().err


def test_the_gated_belief_is_fitted_on_the_pooled_held_out_view(
    robots: tuple[FeatureDataset, FeatureDataset]
) -> None:
    """The belief of a gated bundle is fitted and calibrated on the gate's pooled view of the
    target's own rows, the product of experts it answers with, each row seen by recognisers
    (and, for KEMA, a projection) fitted without its object: a learned plan with temperatures,
    from the target. KEMA's own out-of-fold view, whose projection aligned the held-out object
    with its source rows, is not used."""
    from ikt_ros.belief.tables import table_from_oof
    from ikt_ros.gating.gate import pool as pool_rule

    source, target = robots
    pairs = [(c, c) for c in target.contexts("tgt")]
    train = target.objects("tgt")[:10]
    model = train_transfer(TransferOptions(method="gated", augment=2, gate_params=UNIFORM),
                           target, "tgt", train, pairs, source=source, source_robot="src",
                           source_objects=source.objects("src")[10:])
    assert isinstance(model, GatedModel)
    oof = model.recognizer.oof_
    assert set(oof) == set(model.gates)
    key = "hold-force"
    gate = model.gates[key]
    assert 0 < gate.weights["kema"] < 1
    view = oof[key]
    real = view.trials >= 0  # the target's recorded trials (augmented rows: -1)
    assert set(view.groups[real]) == set(train) and real.sum() == 10 * 5
    candidates = {}
    for m, comp in model.components.items():
        o = comp.recognizer.oof_[key]
        rows = np.flatnonzero(o.trials >= 0)  # KEMA's rows: source rows first, then target
        p = np.zeros((len(rows), len(model.classes)))
        p[:, np.searchsorted(model.classes, comp.recognizer.classes_)] = o.proba[rows]
        candidates[m] = p
        assert np.array_equal(o.groups[rows], view.groups[real])
    assert np.allclose(view.proba[real].sum(axis=1), 1.0)
    assert not np.allclose(view.proba[real], pool_rule(gate.weights, candidates, "log"))
    table = table_from_oof(model.recognizer)
    assert table is not None and set(table.objects) <= set(train)
    bundle = build_bundle({"weight": model}, target_robot="tgt",
                          target_config=target.feature_config("tgt"), source_robot="src",
                          source_config=source.feature_config("src"), target_objects=train)
    belief = bundle.manifest["belief"]
    assert belief["plan"]["policy"] == "learned"
    assert belief["temperatures_from"] == {"weight": "target"}
    assert len(belief["fusion"]["tasks"]["weight"]["temperatures"]) == 1  # one behavior


def test_held_out_kema_never_sees_the_rows_object(
    robots: tuple[FeatureDataset, FeatureDataset]
) -> None:
    """A row's held-out KEMA probabilities do not depend on its object's other rows (they are
    out of the projection and the recogniser), and every row gets a distribution."""
    from ikt_ros.dataset import LabeledRows, labeled_rows
    from ikt_ros.gating.model import held_out_kema_proba

    source, target = robots
    ctx = Context("hold", "force")
    train = target.objects("tgt")[:10]
    t_rows = labeled_rows(target, "tgt", ctx, train, "weight")
    s_rows = [labeled_rows(source, "src", ctx, source.objects("src")[10:], "weight")]
    classes = sorted(set(s_rows[0].y.tolist()))
    options = TransferOptions(method="gated")
    base = held_out_kema_proba(options, s_rows, t_rows, classes)
    assert base.shape == (len(t_rows.y), len(classes))
    assert np.allclose(base.sum(axis=1), 1.0)
    first = np.flatnonzero(t_rows.groups == train[0])
    X = t_rows.X.copy()
    X[first[1:]] += 0.5 * X.std(axis=0)  # the object's other trials
    moved = held_out_kema_proba(options, s_rows,
                                LabeledRows(X, t_rows.y, t_rows.groups, t_rows.trials), classes)
    assert np.allclose(moved[first[0]], base[first[0]])


def _with_held_out(ev: GateEvidence, kema_right: float, seed: int = 0) -> GateEvidence:
    """``ev`` with a held-out KEMA view that is fairly sure (0.6-0.95) and right on a share
    ``kema_right`` of the objects, of a wrong class on the others (in-projection view
    unchanged)."""
    rng = np.random.default_rng(seed)
    objects = np.unique(ev.groups)
    wrong_objects = objects[rng.permutation(len(objects))[:round((1 - kema_right)
                                                                  * len(objects))]]
    wrong = np.isin(ev.groups, wrong_objects)
    guess = np.where(wrong, (ev.y + 1) % 4, ev.y)
    sure = rng.uniform(0.6, 0.95, len(ev.y))  # how sure, row by row
    held = np.repeat(((1 - sure) / 3)[:, None], 4, axis=1)
    held[np.arange(len(ev.y)), guess] = sure
    return GateEvidence(proba=ev.proba, y=ev.y, groups=ev.groups,
                        source_accuracy=ev.source_accuracy, chance=ev.chance,
                        held_out={"kema": held})


HONEST = {"held_out": 1.0}
"""Round 5's reading of the evidence: KEMA's held-out view in place of its in-projection one."""


def test_a_bad_held_out_view_takes_kemas_weight_away() -> None:
    """KEMA looks perfect out of fold (its projection saw the held-out objects' labels) but is
    wrong on every object once held out of the projection too: read honestly, the evidence
    gives the baseline the lead; read as round 4 did, KEMA keeps a share."""
    ev = _with_held_out(_significance_evidence(kema_right=1.0, n_objects=8), kema_right=0.0)
    honest = decide(ev, HONEST)
    leaky = decide(ev, {"held_out": 0.0})
    assert honest.evidence["oof_accuracy_kema"] == 0.0
    assert leaky.evidence["oof_accuracy_kema"] == 1.0
    assert leaky.weights["kema"] >= 0.25  # the skill rule's cap leaves KEMA 0.3
    assert honest.weights["baseline"] > 0.75 > honest.weights["kema"]
    assert honest.method == "baseline"


def test_a_good_held_out_view_keeps_kemas_weight() -> None:
    """The held-out view right where the baseline is at chance: KEMA leads, as its
    in-projection evidence alone would also have said; and evidence without a held-out view
    (EDN, property correspondence) is read as before."""
    base = _evidence("kema", n_objects=8)
    ev = _with_held_out(base, kema_right=1.0)
    honest = decide(ev, {**UNIFORM, **HONEST})
    assert honest.weights["kema"] > 0.75
    assert honest.evidence["oof_accuracy_kema"] == 1.0
    assert decide(base, {**UNIFORM, **HONEST}).weights == decide(base, UNIFORM).weights
    assert ev.honest().proba["baseline"] is ev.proba["baseline"]


def test_train_gated_gives_the_gate_kemas_held_out_view(
    robots: tuple[FeatureDataset, FeatureDataset], monkeypatch: pytest.MonkeyPatch
) -> None:
    """Every context's gate gets KEMA's held-out view of the target's rows (one distribution
    per row, the rows of the out-of-fold evidence), and its decision reads it."""
    import ikt_ros.gating.model as gm

    seen: list[GateEvidence] = []
    real_decide = gm.decide

    def spy(ev: GateEvidence, params: dict[str, float] | None = None) -> GateDecision:
        seen.append(ev)
        return real_decide(ev, params)

    monkeypatch.setattr(gm, "decide", spy)
    source, target = robots
    pairs = [(c, c) for c in target.contexts("tgt")]
    model = train_transfer(TransferOptions(method="gated", augment=1, gate_params=HONEST),
                           target, "tgt", target.objects("tgt")[:10], pairs, source=source,
                           source_robot="src", source_objects=source.objects("src")[10:])
    assert isinstance(model, GatedModel)
    assert len(seen) == len(pairs)
    for ev, key in zip(seen, model.gates, strict=True):
        held = ev.held_out["kema"]
        assert held.shape == ev.proba["kema"].shape
        assert np.allclose(held.sum(axis=1), 1.0)
        assert not np.allclose(held, ev.proba["kema"])
        valid = ev.honest().valid()
        expected = np.mean((np.argmax(held, axis=1) == ev.y)[valid])
        assert model.gates[key].evidence["oof_accuracy_kema"] == pytest.approx(expected,
                                                                                abs=1e-4)


def test_a_kema_bundle_fitted_on_the_gated_held_out_view_says_so(
    robots: tuple[FeatureDataset, FeatureDataset]
) -> None:
    """The KEMA bundle trained beside a gated one takes, per context, the gated model's view of
    the target's rows held out from KEMA's projection (no new fit): its episodes are those
    rows, its manifest names the view, and a KEMA model whose rows do not line up is refused."""
    import dataclasses

    from ikt_ros.belief.tables import table_from_oof
    from ikt_ros.gating.model import HELD_OUT_VIEW, held_out_view, with_held_out_view

    source, target = robots
    pairs = [(c, c) for c in target.contexts("tgt")]
    train = target.objects("tgt")[:10]
    kw = dict(source=source, source_robot="src", source_objects=source.objects("src")[10:])
    cache: dict = {}
    kema = train_transfer(TransferOptions(method="kema", augment=2), target, "tgt", train, pairs,
                          projection_cache=cache, **kw)
    gated = train_transfer(TransferOptions(method="gated", augment=2, gate_params=UNIFORM),
                           target, "tgt", train, pairs, projection_cache=cache, **kw)
    assert isinstance(gated, GatedModel)
    key = "hold-force"
    held = gated.held_out["kema"][key]
    oof, keys = held_out_view(kema.recognizer, gated)
    assert key in keys and set(keys) == set(gated.held_out["kema"])
    own = kema.recognizer.oof_[key]
    real = own.trials >= 0
    assert np.array_equal(oof[key].groups, own.groups[real])
    # the probabilities are the held-out ones, not the recogniser's (which saw the object)
    cols = np.searchsorted(kema.recognizer.classes_, gated.classes)
    assert np.allclose(oof[key].proba[:, cols], held.proba[held.trials >= 0])
    assert not np.allclose(oof[key].proba, own.proba[real])
    models, info = with_held_out_view({"weight": kema}, {"weight": gated})
    assert info == {"fitted_on": HELD_OUT_VIEW, "held_out_contexts": {"weight": len(keys)}}
    before, after = table_from_oof(kema.recognizer), table_from_oof(models["weight"].recognizer)
    assert before is not None and after is not None
    assert not np.allclose(before.log_p[key], after.log_p[key])
    bundle = build_bundle(models, target_robot="tgt", target_config=target.feature_config("tgt"),
                          source_robot="src", source_config=source.feature_config("src"),
                          target_objects=train)
    assert bundle.manifest["belief"]["fitted_on"] == "recogniser out of fold"
    bundle.manifest["belief"].update(info)  # as the demo records it
    assert bundle.manifest["belief"]["fitted_on"] == HELD_OUT_VIEW
    # a recogniser trained on other objects' rows cannot take the view
    other = train_transfer(TransferOptions(method="kema", augment=2), target, "tgt",
                           target.objects("tgt")[1:11], pairs, **kw)
    with pytest.raises(ModelError, match="do not line up"):
        held_out_view(other.recognizer, gated)
    # nothing held out (a gate that gives KEMA no weight): the recogniser's view is kept
    none = dataclasses.replace(gated, held_out={})
    kept, info = with_held_out_view({"weight": kema}, {"weight": none})
    assert kept["weight"] is kema and info["fitted_on"] == "recogniser out of fold"


def _proba_bytes(model: object, X: dict[str, np.ndarray]) -> bytes:
    """Every context's probabilities of ``X`` and the held-out views, as bytes."""
    out = b"".join(np.ascontiguousarray(model.context_proba(k, x)).tobytes()  # type: ignore[attr-defined]
                   for k, x in sorted(X.items()))
    for view in getattr(model, "held_out", {}).values():
        out += b"".join(v.proba.tobytes() for _, v in sorted(view.items()))
    return out


def test_kema_and_gated_share_fits_bit_for_bit_in_either_order(
    robots: tuple[FeatureDataset, FeatureDataset]
) -> None:
    """Trained with one projection cache, the ``kema`` model and the ``gated`` model's KEMA
    candidate share the projections and the recogniser (the same object, fitted once), and
    the models are bit for bit those trained alone, ``gated`` first or ``kema`` first (the
    demo trains ``gated`` first; its held-out folds follow each context's KEMA fit)."""
    from ikt_ros.projection.kema import clear_memo

    source, target = robots
    pairs = [(c, c) for c in target.contexts("tgt")]
    train = target.objects("tgt")[:10]
    kw = dict(source=source, source_robot="src", source_objects=source.objects("src")[10:])
    X = {c.key: target.block("tgt", c).X[-20:] for _, c in pairs}
    kema_opt = TransferOptions(method="kema", augment=2)
    gated_opt = TransferOptions(method="gated", augment=2, gate_params=UNIFORM)
    clear_memo()
    alone = {m: _proba_bytes(train_transfer(o, target, "tgt", train, pairs, **kw), X)
             for m, o in (("kema", kema_opt), ("gated", gated_opt))}
    for order in (("kema", "gated"), ("gated", "kema")):
        clear_memo()
        cache: dict = {}
        models = {m: train_transfer(kema_opt if m == "kema" else gated_opt, target, "tgt",
                                    train, pairs, projection_cache=cache, **kw) for m in order}
        gated = models["gated"]
        assert isinstance(gated, GatedModel)
        assert gated.components["kema"].recognizer is models["kema"].recognizer
        assert {m: _proba_bytes(models[m], X) for m in alone} == alone


def test_the_skill_rule_bound_can_count_every_target_object() -> None:
    """Ten target objects, eight with a class-mate (an unbalanced target): the skill rule
    applies by its default count (eight <= ``skill_objects``) and not when every object is
    counted (``skill_by_total``, measured and not adopted: docs/simulator.md)."""
    labels = [0] * 5 + [1] * 3 + [2, 3]  # demo design seed 3's weights: 150, 50, 22, 100 g
    y = np.repeat(np.array(labels), 5)
    groups = np.repeat(np.array([f"o{i}" for i in range(len(labels))]), 5)
    base = np.full((len(y), 4), 0.1)
    base[np.arange(len(y)), y] = 0.7
    single = np.isin(groups, ["o8", "o9"])
    base[single, y[single]] = 0.0  # alone in its class: never known out of fold
    base /= base.sum(axis=1, keepdims=True)
    kema = np.full((len(y), 4), 0.02)
    kema[np.arange(len(y)), y] = 0.94
    ev = GateEvidence(proba={"baseline": base, "kema": kema}, y=y, groups=groups,
                      source_accuracy={"kema": 0.85})
    assert decide(ev).evidence["valid_objects"] == 8
    assert decide(ev).weights["baseline"] == pytest.approx(GATE_DEFAULTS["skill_max"])
    by_total = decide(ev, {"skill_by_total": 1.0})
    assert by_total.weights == decide(ev, {"skill_slope": 0.0}).weights
    assert "skill_floor" not in by_total.evidence
    # six objects in all: both counts are within the bound
    few = _leaky_evidence(baseline_right=1.0)
    assert decide(few, {"skill_by_total": 1.0}).weights == decide(few).weights
