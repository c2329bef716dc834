"""SessionTable, the core behind transfer_node's object sessions: keying, idle timeout, cap.

A two-class task with one context per behavior, so every posterior can be checked by hand.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from ikt_ros.belief import (
    ExplorationPlan,
    FusionModel,
    SessionTable,
    TaskFusion,
    TrialEvidence,
    session_key,
)
from ikt_ros.errors import ConfigError, ModelError

S = 1_000_000_000
FUSION = FusionModel(tasks={"weight": TaskFusion(("light", "heavy"), {
    "shake-effort": 1.0, "drop-effort": 1.0, "push-effort": 1.0})})
PLAN = ExplorationPlan(order=("shake", "drop", "push"), threshold=0.99)


def trial(behavior: str, t_s: float, p_heavy: float = 0.8) -> TrialEvidence:
    p = np.array([1 - p_heavy, p_heavy])
    return TrialEvidence(behavior, round(t_s * S), {"weight": {f"{behavior}-effort": p}})


def table(**kwargs: Any) -> SessionTable:
    return SessionTable(FUSION, PLAN, **kwargs)


def test_key_rule() -> None:
    assert session_key("obj-3", "red-rice-50g") == "obj-3"
    assert session_key("", "red-rice-50g") == "red-rice-50g"
    assert session_key("", "") is None


def test_sessions_keep_their_own_trials_and_plan() -> None:
    t = table()
    a = t.add(trial("shake", 1), object_id="a", robot="ur5")
    b = t.add(trial("shake", 2, 0.3), object_id="b", robot="ur5")
    a = t.add(trial("drop", 3), object_id="a", robot="ur5")
    assert a.belief.behaviors == ["shake", "drop"] and b.belief.behaviors == ["shake"]
    assert a.step.behavior == "push" and not a.step.done
    report = a.report()
    assert report.stamp_ns == 3 * S and report.object_key == "a"
    assert report.properties["weight"].label == "heavy"
    assert report.properties["weight"].probability > 0.8  # two agreeing trials: surer than one
    assert t.find().key == "a" and t.find("b") is b and len(t) == 2
    a = t.add(trial("push", 4), object_id="a", robot="ur5")
    assert a.step.done and a.report().next_behavior is None  # nothing left
    assert t.counts["opened"] == 2 and t.counts["trials"] == 4


def test_idle_timeout_in_sensor_time_either_way() -> None:
    t = table(idle_timeout_s=10.0)
    t.add(trial("shake", 100), object_id="a")
    t.add(trial("shake", 105), object_id="b")
    t.add(trial("drop", 112), object_id="b")   # a: idle 12 s
    assert list(t.sessions) == ["b"] and t.counts["idled out"] == 1
    with pytest.raises(ModelError, match=r"'a' \(its session closed: idled out"):
        t.find("a")
    t.add(trial("drop", 50), object_id="c")    # the clock jumped back: b closes as well
    assert list(t.sessions) == ["c"] and t.counts["idled out"] == 2
    assert t.add(trial("push", 51), object_id="a").belief.behaviors == ["push"]  # afresh


def test_cap_evicts_the_least_recently_updated() -> None:
    t = table(max_sessions=2)
    t.add(trial("shake", 1), object_id="a")
    t.add(trial("shake", 2), object_id="b")
    t.add(trial("drop", 3), object_id="a")      # a is now the most recent
    t.add(trial("shake", 4), object_id="c")     # evicts b
    assert list(t.sessions) == ["a", "c"] and t.counts["evicted"] == 1
    with pytest.raises(ModelError, match="evicted"):
        t.find("b")


def test_rolling_sessions_per_robot_and_label_lookup() -> None:
    t = table(idle_timeout_s=10.0)
    t.add(trial("shake", 1), robot="ur5")
    t.add(trial("drop", 2), robot="ur5")
    t.add(trial("shake", 3), robot="baxter")
    t.add(trial("shake", 4), object_label="red-rice-50g")
    assert {k: s.belief.behaviors for k, s in t.sessions.items()} == {
        "ur5#1": ["shake", "drop"], "baxter#1": ["shake"], "red-rice-50g": ["shake"]}
    assert t.find(label="red-rice-50g").key == "red-rice-50g"
    t.add(trial("push", 30), robot="ur5")        # every other session idled out
    assert list(t.sessions) == ["ur5#2"]
    with pytest.raises(ModelError, match="no session of object label 'blue-rice-50g'"):
        t.find(label="blue-rice-50g")


def test_reset_and_bad_bounds() -> None:
    t = table()
    t.add(trial("shake", 1), object_id="a")
    assert t.reset(FUSION, PLAN, "a new bundle was loaded") == 1 and len(t) == 0
    with pytest.raises(ModelError, match="a new bundle"):
        t.find("a")
    with pytest.raises(ModelError, match="no object session yet"):
        t.find()
    with pytest.raises(ConfigError, match="max_sessions"):
        table(max_sessions=0)
    with pytest.raises(ConfigError, match="idle timeout"):
        table(idle_timeout_s=0.0)
