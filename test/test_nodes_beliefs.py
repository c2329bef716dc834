"""transfer_node's object beliefs: one session per object, published after every trial.

Features are those of real simulated UR5 trials (extracted as the feature extractor does), the
bundle a baseline trained on other simulated trials of the same objects; the expected beliefs
are computed with the core API (:class:`~ikt_ros.belief.ObjectBelief`) from the same trials.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import test_nodes_support as support

from ikt_ros.belief import ExplorationPlan, FusionModel, ObjectBelief, TrialEvidence
from ikt_ros.bundle import load_bundle
from ikt_ros.config import load_profile
from ikt_ros.errors import ConfigError
from ikt_ros.features.extractor import extract_features
from ikt_ros.io import convert
from ikt_ros.nodes.transfer_node import BELIEF, TransferNode
from ikt_ros.records import TrialFeatures
from ikt_ros.runtime import messages
from ikt_ros.runtime.interfaces import belief_from_msg, trial_features_msg
from ikt_ros.runtime.node import NodeBase
from ikt_ros.runtime.offline import OfflineHost
from ikt_ros.runtime.qos import reliable
from ikt_ros.sim.session import simulate_trials

SERVICE = "ikt_ros_msgs/srv/PredictProperties"
S = 1_000_000_000


@pytest.fixture(scope="session")
def bundle_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return support.sim_bundle(tmp_path_factory.getbasetemp())


@pytest.fixture(scope="module")
def trials() -> dict[tuple[str, str, int], TrialFeatures]:
    """Features of simulated trials: (object, behavior, trial) -> TrialFeatures (seed 11)."""
    config = load_profile("ur5").features
    out = {}
    for trial in simulate_trials("ur5", support.OBJECTS, support.BEHAVIORS, 2, 11):
        out[(trial.object_label, trial.behavior, trial.trial)] = extract_features(trial, config)
    return out


class Probe(NodeBase):
    """Publishes TrialFeatures; keeps the ObjectBelief messages it receives."""

    NODE_NAME = "belief_probe"

    def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.pub = self.create_publisher(self.get_message("ikt_ros_msgs/msg/TrialFeatures"),
                                         "/ikt/trial_features", reliable(100))
        self.beliefs: list[Any] = []
        self.create_subscription(self.get_message("ikt_ros_msgs/msg/ObjectBelief"),
                                 "/ikt/object_beliefs", self.beliefs.append, reliable(100))


def host_with(bundle: Path, **parameters: Any) -> tuple[OfflineHost, TransferNode, Probe]:
    host = OfflineHost(parameters={"transfer_node": {"bundle_path": str(bundle), **parameters}})
    node = host.add_node(TransferNode)
    probe = host.add_node(Probe)
    return host, node, probe


def send(host: OfflineHost, probe: Probe, features: TrialFeatures, *, t_s: float,
         object_id: str, label: str = "") -> None:
    """Publish one trial as ``object_id`` (unlabeled unless ``label``), END at ``t_s``."""
    end = round(t_s * S)
    record = dataclasses.replace(features, object_id=object_id, object_label=label,
                                 start_ns=end - 2 * S, end_ns=end)
    probe.pub.publish(trial_features_msg(record, load_profile("ur5").features))
    host.spin_until_idle()


def ask(host: OfflineHost, **fields: Any) -> Any:
    req = messages.new_message(messages.get_service(SERVICE, "offline").Request)
    req.mode = BELIEF
    for key, value in fields.items():
        setattr(req, key, value)
    return host.call_service("/predict_properties", req)


def expected(bundle_dir: Path, sent: list[TrialFeatures]) -> ObjectBelief:
    """The core API's belief after ``sent`` (the same trials, fused directly)."""
    bundle = load_bundle(bundle_dir)
    belief = ObjectBelief("k", FusionModel.from_bundle(bundle))
    for f in sent:
        belief.update(TrialEvidence(f.behavior, f.end_ns,
                                    bundle.context_probabilities(f.behavior, f.features)))
    return belief


def diagnostics(node: TransferNode) -> dict[str, str]:
    status = node.health.publish().status[0]
    return {kv.key: kv.value for kv in status.values}


def test_interleaved_objects_get_one_belief_per_trial(bundle_dir: Path, trials: dict) -> None:
    host, node, probe = host_with(bundle_dir)
    objects = support.OBJECTS[:3]
    keys = {obj: f"obj-{i + 1}" for i, obj in enumerate(objects)}
    order = [(obj, b) for b in support.BEHAVIORS for obj in objects]  # interleaved
    sent: dict[str, list[TrialFeatures]] = {k: [] for k in keys.values()}
    for i, (obj, behavior) in enumerate(order):
        f = trials[(obj, behavior, 0)]
        send(host, probe, f, t_s=10 + 5 * i, object_id=keys[obj])
        sent[keys[obj]].append(dataclasses.replace(f, end_ns=round((10 + 5 * i) * S)))
    assert len(probe.beliefs) == len(order)  # one belief per trial, each of its own object
    seen: dict[str, list[str]] = {}
    for msg, (obj, behavior) in zip(probe.beliefs, order, strict=True):
        report = belief_from_msg(msg)
        seen.setdefault(report.object_key, []).append(behavior)
        assert report.object_key == keys[obj] and report.object_label == ""
        assert list(report.behaviors) == seen[report.object_key]
        assert report.done or report.next_behavior in support.BEHAVIORS
        assert report.done == (not msg.next_behavior)
    # the last belief of each object is the core fusion of that object's trials only
    for key, features in sent.items():
        want = expected(bundle_dir, features)
        got = belief_from_msg([m for m in probe.beliefs if m.object_key == key][-1])
        for task in ("weight", "content"):
            np.testing.assert_allclose(got.properties[task].probabilities,
                                       want.posterior(task).probabilities, atol=1e-6)
            assert got.properties[task].label == want.posterior(task).label
    values = diagnostics(node)
    assert values["object sessions open"] == "3" and values["object sessions opened"] == "3"
    assert values["beliefs published"] == str(len(order))
    answer = ask(host, object_key="obj-2")
    assert answer.success, answer.message
    assert answer.belief.object_key == "obj-2"
    assert list(answer.belief.behaviors) == list(support.BEHAVIORS)
    latest = ask(host)
    assert latest.success and latest.belief.object_key == keys[order[-1][0]]
    unknown = ask(host, object_key="obj-9")
    assert not unknown.success
    assert "no session of object 'obj-9'" in unknown.message and "obj-1" in unknown.message


def test_a_repeated_behavior_is_fused_again(bundle_dir: Path, trials: dict) -> None:
    host, _, probe = host_with(bundle_dir)
    obj = support.OBJECTS[1]
    first, again = trials[(obj, "shake", 0)], trials[(obj, "shake", 1)]
    send(host, probe, first, t_s=10, object_id="cup")
    send(host, probe, again, t_s=15, object_id="cup")
    one, two = (belief_from_msg(m) for m in probe.beliefs)
    assert one.behaviors == ("shake",) and two.behaviors == ("shake", "shake")
    want = expected(bundle_dir, [first, again])
    for task in ("weight", "content"):
        np.testing.assert_allclose(two.properties[task].probabilities,
                                   want.posterior(task).probabilities, atol=1e-6)
        assert not np.allclose(one.properties[task].probabilities,
                               two.properties[task].probabilities)
    assert two.done or two.next_behavior in support.BEHAVIORS


def test_an_idle_session_closes(bundle_dir: Path, trials: dict) -> None:
    host, node, probe = host_with(bundle_dir, session_idle_timeout_s=30.0)
    a, b = support.OBJECTS[:2]
    send(host, probe, trials[(a, "shake", 0)], t_s=100, object_id="a")
    send(host, probe, trials[(b, "shake", 0)], t_s=120, object_id="b")  # a idle 20 s: open
    assert ask(host, object_key="a").success
    send(host, probe, trials[(b, "drop", 0)], t_s=140, object_id="b")   # a idle 40 s: closed
    refused = ask(host, object_key="a")
    assert not refused.success and "idled out" in refused.message
    values = diagnostics(node)
    assert values["object sessions idled out"] == "1" and values["object sessions open"] == "1"
    # the same key coming back starts afresh
    send(host, probe, trials[(a, "drop", 0)], t_s=150, object_id="a")
    assert belief_from_msg(probe.beliefs[-1]).behaviors == ("drop",)
    assert ask(host, object_key="b").belief.behaviors == ["shake", "drop"]


def test_the_session_cap_evicts_the_least_recent(bundle_dir: Path, trials: dict) -> None:
    host, node, probe = host_with(bundle_dir, max_sessions=2)
    for i, obj in enumerate(support.OBJECTS[:3]):
        send(host, probe, trials[(obj, "push", 0)], t_s=10 + i, object_id=f"o{i}")
    send(host, probe, trials[(support.OBJECTS[1], "drop", 0)], t_s=20, object_id="o1")
    assert not ask(host, object_key="o0").success
    assert "evicted" in ask(host, object_key="o0").message
    assert ask(host, object_key="o1").belief.behaviors == ["push", "drop"]
    values = diagnostics(node)
    assert values["object sessions evicted (cap)"] == "1"
    assert values["object sessions open"] == "2" and values["object sessions opened"] == "3"
    with pytest.raises(ConfigError, match="max_sessions"):
        host_with(bundle_dir, max_sessions=0)


def test_keys_fall_back_to_the_label_then_to_a_rolling_session(bundle_dir: Path,
                                                               trials: dict) -> None:
    host, _, probe = host_with(bundle_dir, session_idle_timeout_s=30.0)
    a = support.OBJECTS[0]
    send(host, probe, trials[(a, "shake", 0)], t_s=10, object_id="", label=a)
    send(host, probe, trials[(a, "drop", 0)], t_s=12, object_id="", label=a)
    send(host, probe, trials[(a, "push", 0)], t_s=14, object_id="")
    send(host, probe, trials[(a, "shake", 1)], t_s=16, object_id="")
    send(host, probe, trials[(a, "drop", 1)], t_s=100, object_id="")  # idle: a new session
    keys = [(m.object_key, list(m.behaviors)) for m in probe.beliefs]
    assert keys == [(a, ["shake"]), (a, ["shake", "drop"]), ("ur5#1", ["push"]),
                    ("ur5#1", ["push", "shake"]), ("ur5#2", ["drop"])]
    by_label = ask(host, object_label=a)
    assert not by_label.success  # its session idled out too
    assert ask(host, object_key="ur5#2").success


def test_a_new_bundle_closes_the_sessions(bundle_dir: Path, trials: dict,
                                          tmp_path_factory: pytest.TempPathFactory) -> None:
    host, node, probe = host_with(bundle_dir)
    send(host, probe, trials[(support.OBJECTS[0], "shake", 0)], t_s=10, object_id="a")
    other = support.synthetic_bundle(tmp_path_factory.getbasetemp())
    (ok,) = host.set_parameters("transfer_node", {"bundle_path": str(other)})
    assert ok.successful
    assert not ask(host, object_key="a").success
    assert node.health.counters["object sessions closed (new bundle)"] == 1


def test_belief_before_any_trial_and_without_a_bundle(bundle_dir: Path,
                                                      tmp_path: Path) -> None:
    host, _, _ = host_with(bundle_dir)
    first = ask(host)
    assert not first.success and "no object session yet" in first.message
    bare, _, _ = host_with(tmp_path / "missing")
    refused = ask(bare, object_key="a")
    assert not refused.success and "no bundle loaded" in refused.message


def test_gain_and_stamp_of_a_belief(bundle_dir: Path, trials: dict) -> None:
    host, _, probe = host_with(bundle_dir)
    send(host, probe, trials[(support.OBJECTS[2], "drop", 0)], t_s=42, object_id="x")
    (msg,) = probe.beliefs
    assert convert.header_ns(msg) == 42 * S
    plan = ExplorationPlan.from_bundle(load_bundle(bundle_dir))
    assert msg.gain_unit == plan.gain
    gain = float(msg.expected_gain)
    assert math.isnan(gain) or gain >= 0.0


def test_the_operator_overrides_the_plan_at_run_time(bundle_dir: Path, trials: dict) -> None:
    host, node, probe = host_with(bundle_dir)
    obj = support.OBJECTS[0]
    send(host, probe, trials[(obj, "push", 0)], t_s=10, object_id="a")
    bundle_plan = ExplorationPlan.from_bundle(load_bundle(bundle_dir))
    assert bundle_plan.policy == "fixed"  # this bundle carries no fitted plan
    (ok,) = host.set_parameters("transfer_node", {"exploration_policy": "active"})
    assert ok.successful and node.sessions is not None
    assert node.sessions.plan.policy == "active"
    assert node.sessions.plan.order == bundle_plan.order
    send(host, probe, trials[(obj, "push", 1)], t_s=15, object_id="a")
    # no confusions in the bundle: active follows the order, shake first of those not done
    assert probe.beliefs[-1].next_behavior == "shake" or probe.beliefs[-1].done
    # a stop confidence no posterior misses settles every object after one trial ...
    (ok,) = host.set_parameters("transfer_node", {"stop_confidence": 0.01})
    assert ok.successful
    send(host, probe, trials[(support.OBJECTS[1], "drop", 0)], t_s=20, object_id="b")
    last = probe.beliefs[-1]
    assert last.done and last.next_behavior == ""
    # ... and 1.0 only a certain one: the same trial, another object, goes on
    (ok,) = host.set_parameters("transfer_node", {"stop_confidence": 1.0})
    assert ok.successful
    send(host, probe, trials[(support.OBJECTS[1], "drop", 0)], t_s=25, object_id="c")
    assert not probe.beliefs[-1].done and probe.beliefs[-1].next_behavior
    # a policy the plan does not know is refused; the one in use stays
    (refused,) = host.set_parameters("transfer_node", {"exploration_policy": "greedy"})
    assert not refused.successful and "greedy" in refused.reason
    assert node.policy == "active" and node.sessions.plan.policy == "active"
    assert node.health.counters["refused parameter changes"] == 1
    # back to the bundle's own plan
    results = host.set_parameters("transfer_node", {"exploration_policy": "",
                                                    "stop_confidence": 0.0})
    assert [r.successful for r in results] == [True, True]
    assert node.sessions.plan == bundle_plan


def test_a_start_up_plan_override_applies_to_the_first_trial(bundle_dir: Path,
                                                            trials: dict) -> None:
    host, node, probe = host_with(bundle_dir, stop_confidence=0.01)
    send(host, probe, trials[(support.OBJECTS[2], "shake", 0)], t_s=10, object_id="a")
    assert probe.beliefs[-1].done
    assert node.sessions is not None and node.sessions.plan.thresholds_by_k == {}


def test_an_unknown_start_up_policy_falls_back_to_the_bundles(bundle_dir: Path,
                                                             trials: dict) -> None:
    host, node, probe = host_with(bundle_dir, exploration_policy="greedy")
    assert node.policy == "" and node.health.counters["refused parameter changes"] == 1
    assert node.sessions is not None
    assert node.sessions.plan == ExplorationPlan.from_bundle(load_bundle(bundle_dir))
    send(host, probe, trials[(support.OBJECTS[0], "shake", 0)], t_s=10, object_id="a")
    assert len(probe.beliefs) == 1
