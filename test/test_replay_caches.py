"""What the replay keeps between calls gives what computing it again gives (issue 16).

The replay's per-trial and per-tick work reuses: each decoded chunk's positions as lists (bisect
instead of ``searchsorted``), the numbering of a chunk's connections, a recogniser's class
columns per context, an SVM's support-vector norms and a trial's ``log(eps + p)`` terms in
the belief fusion. Each is compared here with the computation it stands for.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from ikt_ros.belief import FusionModel, ObjectBelief, TaskFusion, TrialEvidence
from ikt_ros.config import load_profile
from ikt_ros.errors import ModelError
from ikt_ros.io.bags import BagReader
from ikt_ros.io.lookahead import _numbered, decoded_chunks
from ikt_ros.recognition import CombinedRecognizer, ContextClassifier
from ikt_ros.sim.bag import write_bag
from ikt_ros.sim.session import simulate
from ikt_ros.svm import ovo_decision

UR5 = load_profile("ur5")


def _numbered_by_dict(conns: list[Any]) -> tuple[list[Any], list[int]]:
    number: dict[int, int] = {}
    firsts: list[Any] = []
    for conn in conns:
        if id(conn) not in number:
            number[id(conn)] = len(firsts)
            firsts.append(conn)
    return firsts, [number[id(c)] for c in conns]


@pytest.mark.parametrize("seed", range(5))
def test_connections_are_numbered_by_first_appearance(seed: int) -> None:
    rng = np.random.default_rng(seed)
    pool = [object() for _ in range(int(rng.integers(1, 6)))]
    conns = [pool[int(i)] for i in rng.integers(0, len(pool), size=int(rng.integers(0, 300)))]
    firsts, codes = _numbered(conns)
    want_firsts, want_codes = _numbered_by_dict(conns)
    assert [id(c) for c in firsts] == [id(c) for c in want_firsts]
    assert codes.tolist() == want_codes


def test_decoded_chunk_spans_are_what_searchsorted_gives(tmp_path: Path) -> None:
    """On a simulated MCAP bag (joint states, wrenches, audio, events): the spans bag_replay
    takes from each chunk, against numpy's searchsorted on the chunk's arrays."""
    write_bag(tmp_path / "bag", UR5, simulate("ur5", ["blue-rice-100g"], ["shake", "drop"], 1))
    rng = np.random.default_rng(0)
    seen = 0
    with BagReader(tmp_path / "bag") as bag:
        for chunk in decoded_chunks(bag, list(bag.select(None)),
                                    lambda conn: bag.batch_decodable(conn.msgtype)):
            covered = sorted(chunk.singles.tolist() + [int(i) for r in chunk.runs
                                                      for i in r.index])
            assert covered == list(range(chunk.n))  # every message once
            times = chunk.times
            for t in [int(times[0]) - 1, int(times[-1]), *rng.integers(times[0], times[-1], 20)]:
                assert chunk.upto(int(t)) == int(np.searchsorted(times, t, side="right"))
            for _ in range(20):
                start, stop = sorted(int(v) for v in rng.integers(0, chunk.n + 1, size=2))
                lo, hi = np.searchsorted(chunk.singles, (start, stop))
                assert chunk.singles_in(start, stop) == chunk.singles[lo:hi].tolist()
                for run in chunk.runs:
                    want = tuple(int(v) for v in np.searchsorted(run.index, (start, stop)))
                    assert run.rows_in(start, stop) == want
            seen += chunk.n
    assert seen > 1000


def _classifier(classes: tuple[str, ...], seed: int) -> ContextClassifier:
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(12 * len(classes), 4)) + np.repeat(np.arange(len(classes)), 12)[:, None]
    y = np.repeat(np.asarray(classes), 12)
    groups = np.asarray([f"{c}-{i % 4}" for c, i in zip(y, range(len(y)), strict=True)])
    return ContextClassifier(n_splits=2).fit(X, y, groups)


def test_class_columns_follow_the_classes_in_use() -> None:
    """A context knowing all classes, another a subset: its columns land where its classes
    are; a recogniser whose class tuple is replaced maps again."""
    full, part = _classifier(("a", "b", "c"), 1), _classifier(("a", "c"), 2)
    rec = CombinedRecognizer(classifiers_={"k1": full, "k2": part}, classes_=("a", "b", "c"),
                             weights_={"k1": 0.5, "k2": 0.5})
    x = np.random.default_rng(3).normal(size=(5, 4))
    assert np.array_equal(rec.context_proba("k1", x), full.predict_proba(x))
    got = rec.context_proba("k2", x)
    assert np.array_equal(got[:, [0, 2]], part.predict_proba(x)) and not got[:, 1].any()
    assert np.array_equal(rec.context_proba("k2", x), got)  # kept: the same numbers
    rec.classes_ = ("a", "c", "z")
    again = rec.context_proba("k2", x)
    assert np.array_equal(again[:, :2], part.predict_proba(x)) and not again[:, 2].any()


def test_ovo_decision_with_the_kept_norms_equals_the_formula() -> None:
    clf = _classifier(("a", "b", "c"), 4)
    assert clf.svm_ is not None and clf.scaler_ is not None
    x = clf.scaler_.transform(np.random.default_rng(5).normal(size=(6, 4)))
    sv, state = clf.svm_.support_vectors, clf.svm_
    for _ in range(2):  # the first call computes the norms, the second reuses them
        sq = np.einsum("ij,ij->i", x, x)[:, None] + np.einsum("ij,ij->i", sv, sv)[None, :]
        sq -= 2.0 * (x @ sv.T)
        np.maximum(sq, 0.0, out=sq)
        K = np.exp(-state.gamma * sq)
        from ikt_ros.svm import _pairs

        want = _pairs(state).coef.times(K) + state.intercept
        assert np.array_equal(ovo_decision(state, x), want)


def _evidence(rng: np.random.Generator, behavior: str, trial: int) -> TrialEvidence:
    p = rng.dirichlet(np.ones(3), size=2)
    return TrialEvidence(behavior=behavior, t_ns=trial, trial=trial, probabilities={
        "weight": {f"{behavior}-force": p[0], f"{behavior}-audio": p[1]}})


def test_fused_log_terms_kept_on_trials_give_the_same_posterior() -> None:
    rng = np.random.default_rng(6)
    weights = {f"{b}-{m}": float(rng.uniform(0.1, 1)) for b in ("shake", "drop")
               for m in ("force", "audio")}
    fusion = FusionModel(tasks={"weight": TaskFusion(("a", "b", "c"), weights,
                                                     temperatures=(1.3, 0.8),
                                                     repeat_gain=0.4)})
    trials = [_evidence(rng, b, i) for i, b in enumerate(["shake", "drop", "shake", "drop"])]
    belief = ObjectBelief("o", fusion)
    for n, trial in enumerate(trials, start=1):
        belief.update(trial)
        got = belief.posterior("weight").probabilities
        fresh = [TrialEvidence(t.behavior, t.t_ns, t.probabilities, t.trial)
                 for t in trials[:n]]  # new objects: nothing kept
        want = fusion.tasks["weight"].posterior(fresh, "weight")
        assert got == tuple(float(v) for v in want)  # bit for bit
    other = TaskFusion(("a", "b"), weights)  # two classes: the kept terms do not fit it
    with pytest.raises(ModelError, match="3 classes, the fusion expects 2"):
        other.log_scores(trials, "weight")
