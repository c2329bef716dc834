"""The paper's property-recognition protocol (METHOD.md, "Protocols and metrics").

For every fold and every object count ``n``, the target robot has explored the first ``n`` of
its training objects (all trials); each method trains on that and is scored on the fold's test
objects. ``A_all`` is the target trained on all of its *training* objects (never test ones).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ikt_ros.dataset import labeled_rows
from ikt_ros.errors import EvaluationError
from ikt_ros.evaluation.folds import Fold
from ikt_ros.evaluation.metrics import mean_accuracy_delta, summarize
from ikt_ros.evaluation.runner import run_units
from ikt_ros.evaluation.setup import EvalSetup
from ikt_ros.transfer import TransferOptions, source_key, train_transfer

PROPERTY_COUNTS = {
    "weight": (4, 5, 6, 7, 8, 9, 10, 15, 20, 30, 40, 50, 60, 70, 76),
    "content": (7, 8, 9, 10, 11, 12, 15, 20, 30, 40, 50, 60, 70, 76),
}
"""The paper's object counts per task (its NO_OF_OBJECTS)."""


@dataclass(frozen=True)
class UnitResult:
    """Accuracy (fraction) of one method on one fold at one count, combined and per context."""

    method: str
    fold: str
    count: int
    accuracy: float
    per_context: dict[str, float]
    gated: dict[str, Any] = field(default_factory=dict)
    """``gated`` only: ``components`` (each candidate's accuracy on the same test rows) and
    ``gates`` (per context the gate's decision, :meth:`GateDecision.to_dict`)."""


def score_unit(
    setup: EvalSetup,
    method: str,
    fold: Fold,
    train: Sequence[str],
    count: int,
    trials: Sequence[int] | None = None,
    test_trials: Sequence[int] | None = None,
    test_objects: Sequence[str] | None = None,
    source_objects: Sequence[str] | None = None,
) -> UnitResult:
    """Train ``method`` on the target's ``train`` objects and score it on the test objects."""
    options = TransferOptions(
        method=method,
        task=setup.task,
        correspondence=setup.correspondence,
        classifier=setup.classifier,
        augment=setup.augment,
        seed=setup.seed + 7919 * count,
        edn_epochs=setup.edn_epochs,
        device=setup.device,
        torch_threads=setup.torch_threads,
        kema_preset=setup.kema_preset,
        gate_methods=setup.gate_methods,
    )
    tests = list(test_objects if test_objects is not None else fold.test)
    if source_objects is None and method != "baseline" and setup.source is not None:
        source_objects = setup.source_objects(fold.test)
    model = train_transfer(
        options, setup.target, setup.target_robot, list(train), setup.pairs,
        source=setup.source, source_robot=setup.source_robot,
        source_objects=list(source_objects or ()), target_trials=trials,
    )
    Xs = {}
    y_true = None
    for _, t_ctx in setup.pairs:
        rows = labeled_rows(setup.target, setup.target_robot, t_ctx, tests, setup.task,
                            trial_subset=test_trials)
        Xs[t_ctx.key] = rows.X
        if y_true is None:
            y_true = rows.y
        elif not np.array_equal(y_true, rows.y):
            raise EvaluationError(
                f"test rows of {t_ctx.key} do not line up with the other contexts "
                "(every context needs the same trials of every test object)"
            )
    assert y_true is not None
    classes = np.asarray(model.classes, dtype=np.str_)
    combined = float(np.mean(classes[np.argmax(model.predict_proba(Xs), axis=1)] == y_true))
    per_context = {
        k: float(np.mean(classes[np.argmax(model.context_proba(k, X), axis=1)] == y_true))
        for k, X in Xs.items()
    }
    return UnitResult(method, fold.name, count, combined, per_context,
                      gated_details(model, Xs, y_true))


def gated_details(model: Any, Xs: dict[str, Any], y_true: Any) -> dict[str, Any]:
    """For a gated model: every candidate's accuracy on the same rows and the gates."""
    from ikt_ros.gating.model import GatedModel

    if not isinstance(model, GatedModel):
        return {}
    components = {}
    for m, comp in model.components.items():
        classes = np.asarray(comp.classes, dtype=np.str_)
        components[m] = float(np.mean(classes[np.argmax(comp.predict_proba(Xs), axis=1)]
                                      == y_true))
    return {"components": components,
            "gates": {k: g.to_dict() for k, g in model.gates.items()}}


def _property_unit(setup: EvalSetup, method: str, fold: Fold, count: int) -> UnitResult:
    return score_unit(setup, method, fold, fold.train[:count], count)


def run_property_protocol(
    setup: EvalSetup,
    methods: Sequence[str],
    folds: Sequence[Fold],
    counts: Sequence[int],
    *,
    jobs: int = 1,
    backend: str = "loky",
    progress: bool = True,
) -> dict[str, Any]:
    """Run every (method, fold, count) unit and A_all; return the JSON report (see README)."""
    setup.check(tuple(methods))
    n_train = min(len(f.train) for f in folds)
    bad = [c for c in counts if not 1 <= c <= n_train]
    if bad:
        raise EvaluationError(f"counts {bad} outside 1..{n_train} training objects per fold")
    started = time.perf_counter()
    units: list[tuple[Any, ...]] = [(setup, m, f, c) for m in methods for f in folds
                                     for c in counts]
    a_all_units = [(setup, "baseline", f, len(f.train)) for f in folds]
    results = run_units(_property_unit, units + a_all_units, jobs=jobs, backend=backend,
                        desc=f"{setup.task} property protocol", progress=progress)
    elapsed = time.perf_counter() - started
    return property_report(setup, methods, folds, counts, results[: len(units)],
                           results[len(units):], elapsed)


def property_report(
    setup: EvalSetup,
    methods: Sequence[str],
    folds: Sequence[Fold],
    counts: Sequence[int],
    results: Sequence[UnitResult],
    a_all_results: Sequence[UnitResult],
    elapsed_s: float,
    protocol: str = "property",
    mda_m: int = 10,
) -> dict[str, Any]:
    """Aggregate unit results into the report document."""
    a_all = summarize([r.accuracy for r in a_all_results])
    report: dict[str, Any] = {
        "task": setup.task,
        "protocol": protocol,
        "counts": list(counts),
        "classifier": setup.classifier,
        "augment": setup.augment,
        "seed": setup.seed,
        "target_robot": setup.target_robot,
        "source_robot": setup.source_label,
        **({"sources": list(setup.sources)} if setup.sources else {}),
        "pairs": [f"{source_key(s)}->{t.key}" for s, t in setup.pairs],
        "correspondence": setup.correspondence,
        "kema": setup.kema_preset,
        "source_sees_test_objects": setup.source_sees_test_objects,
        "folds": [f.name for f in folds],
        "methods": {},
        "a_all": a_all,
        "mDA": {},
        "elapsed_s": round(elapsed_s, 2),
    }
    for method in methods:
        per_count: dict[str, Any] = {}
        means: dict[int, float] = {}
        for c in counts:
            rs = [r for r in results if r.method == method and r.count == c]
            entry = summarize([r.accuracy for r in rs])
            keys = sorted({k for r in rs for k in r.per_context})
            entry["contexts"] = {
                k: {key: v for key, v in summarize([r.per_context[k] for r in rs]).items()
                    if key != "per_fold"}
                for k in keys
            }
            if any(r.gated for r in rs):
                entry["components"] = {m: summarize([r.gated["components"][m] for r in rs])
                                       for m in rs[0].gated["components"]}
                entry["gates"] = {r.fold: r.gated["gates"] for r in rs}
            per_count[str(c)] = entry
            means[c] = entry["mean"]
        report["methods"][method] = per_count
        report["mDA"][method] = round(mean_accuracy_delta(a_all["mean"], means, m=mda_m), 3)
    return report
