"""transfer_node: ``TrialFeatures`` -> ``PropertyPrediction`` with a model bundle; a service.

Loads the bundle named by the ``bundle_path`` parameter (:func:`~ikt_ros.bundle.load_bundle`).
Setting the parameter at run time (``ros2 param set /transfer_node bundle_path ...``) loads the
new bundle; a bundle that does not load is refused (the parameter keeps its value, the old
bundle stays in use, the reason is logged and returned to the caller). Changes go in two
phases, as rclpy runs them (rclpy/rclpy/node.py, jazzy): the on-set callback only validates
(it loads the candidate bundle and checks the threshold, touching nothing in use); the
post-set callback, called once every callback accepted the whole set, puts them in use. So in
an atomic set ``[bundle_path=good, confidence_threshold=2.0]`` the refused threshold leaves the
old bundle in use. Parameters the node does not declare (rclpy's own, QoS overrides) are left
alone; its other read-at-start-up parameters are refused.

For every message on ``features_topic`` it publishes a ``PropertyPrediction`` on
``predictions_topic`` whose header stamp is the trial's END stamp (sensor time). A property whose
probability is below ``confidence_threshold`` is flagged ``low_confidence``. Features the bundle
cannot take (another feature configuration, an unknown behavior, wrong dimensions) are counted
and logged per cause; the node goes on.

Object beliefs: every trial is also fused into its object's session
(:class:`~ikt_ros.belief.SessionTable`: keyed by the trial's ``object_id``, else its
``object_label``, else one rolling session per robot; at most ``max_sessions`` open, closed after
``session_idle_timeout_s`` of sensor time without a trial) and the session's belief is published
on ``beliefs_topic`` (``ikt_ros_msgs/ObjectBelief``: behaviors fused, fused distributions, the
next behavior with its expected gain, ``done``), one message per trial. Sessions opened, idled
out, evicted and open are counted on ``/diagnostics``; a new bundle closes every session.
The plan is the bundle's (its learned order and stopping thresholds) unless an operator
overrides it at run time: ``exploration_policy`` ("": the bundle's; ``fixed``, ``learned`` or
``active``) and ``stop_confidence`` (0: the bundle's learned thresholds; else every property is
settled once its posterior maximum reaches it, after any number of trials: robot time traded
for accuracy). An override applies to the next trial of every open session.

Service ``predict_properties`` (``ikt_ros_msgs/srv/PredictProperties``; ``/predict_properties``
in the root namespace): mode GIVEN predicts ``request.features``; LATEST the latest trial
received; NAMED the latest trial received with ``request.behavior`` and ``request.trial`` (and
``request.object_label`` when it is not empty; the last ``cache_size`` trials are kept); BELIEF
returns in ``response.belief`` the current belief of the session ``request.object_key`` (else
the latest session of ``request.object_label``; both empty: the latest session). Any problem
(an unknown object included) is answered with ``success=false`` and a human-readable
``message``.

Parameters: ``bundle_path`` (""), ``confidence_threshold`` (0.5), ``features_topic``
(/ikt/trial_features), ``predictions_topic`` (/ikt/predictions), ``beliefs_topic``
(/ikt/object_beliefs), ``service_name`` (predict_properties), ``cache_size`` (256),
``max_sessions`` (64), ``session_idle_timeout_s`` (300.0), ``exploration_policy`` (""),
``stop_confidence`` (0.0), ``diagnostics_period_s`` (1.0).
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Any

from ikt_ros.belief import ExplorationPlan, FusionModel, SessionTable, TrialEvidence
from ikt_ros.belief.plan import POLICIES, with_policy, with_stop_confidence
from ikt_ros.bundle import Bundle, context_of, load_bundle
from ikt_ros.errors import BundleError, ConfigError, IktError, ModelError
from ikt_ros.gating.support import support_notes
from ikt_ros.records import Prediction, TrialFeatures
from ikt_ros.runtime.health import NodeHealth
from ikt_ros.runtime.interfaces import (
    ReceivedFeatures,
    belief_msg,
    prediction_msg,
    trial_features_from_msg,
)
from ikt_ros.runtime.node import NodeBase
from ikt_ros.runtime.params import UNBOUNDED, ParamRange, declare_in_range
from ikt_ros.runtime.qos import reliable

__all__ = ["BELIEF", "GIVEN", "LATEST", "NAMED", "PARAMETER_RANGES", "TransferNode", "main"]

PARAMETER_RANGES: dict[str, ParamRange] = {
    "confidence_threshold": ParamRange(0.0, 1.0),
    "cache_size": ParamRange(1, UNBOUNDED),
    "max_sessions": ParamRange(1, UNBOUNDED),
    "session_idle_timeout_s": ParamRange(1e-3, UNBOUNDED),
    "stop_confidence": ParamRange(0.0, 1.0),
    "diagnostics_period_s": ParamRange(0.0, UNBOUNDED),
}
"""Bounds of the numeric parameters (a ``ParameterDescriptor`` range under rclpy)."""

PLAN_PARAMETERS = ("exploration_policy", "stop_confidence")
"""The operator's overrides of the bundle's exploration plan (settable at run time)."""

RUNTIME_PARAMETERS = ("bundle_path", "confidence_threshold", *PLAN_PARAMETERS)
"""Parameters a running node takes; every other one it declares is read at start-up only."""


def checked_policy(value: Any) -> str:
    """``value`` as an ``exploration_policy``: "" (the bundle's) or one of ``POLICIES``;
    :class:`ConfigError` otherwise (the one check for a set and for a start-up value)."""
    if value not in ("", *POLICIES):
        raise ConfigError(f"exploration_policy {value!r}: expected '' (the bundle's) or one "
                          f"of {', '.join(POLICIES)}")
    return str(value)


GIVEN, LATEST, NAMED, BELIEF = 0, 1, 2, 3
MODES = {GIVEN: "GIVEN", LATEST: "LATEST", NAMED: "NAMED", BELIEF: "BELIEF"}


class TransferNode(NodeBase):
    """Predicts object properties of every trial; answers ``predict_properties``."""

    NODE_NAME = "transfer_node"

    def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self._startup_parameters: set[str] = set()
        self._staged: dict[str, Bundle] = {}  # validated, not yet applied (two-phase set)
        param = self._declare
        bundle_path = param("bundle_path", "")
        self.threshold = float(param("confidence_threshold", 0.5))
        features_topic = param("features_topic", "/ikt/trial_features")
        predictions_topic = param("predictions_topic", "/ikt/predictions")
        service_name = param("service_name", "predict_properties")
        self.cache_size = param("cache_size", 256)
        beliefs_topic = param("beliefs_topic", "/ikt/object_beliefs")
        self.max_sessions = int(param("max_sessions", 64))
        self.idle_timeout_s = float(param("session_idle_timeout_s", 300.0))
        self.policy = str(param("exploration_policy", ""))
        self.stop_confidence = float(param("stop_confidence", 0.0))
        period = param("diagnostics_period_s", 1.0)

        self.health = NodeHealth(self, period_s=period)
        self.health.sources.append(self._report)
        self.bundle: Bundle | None = None
        self.sessions: SessionTable | None = None
        self.latest: ReceivedFeatures | None = None
        self.cache: OrderedDict[tuple[str, int, str], ReceivedFeatures] = OrderedDict()
        self._result_cls = self.get_message("rcl_interfaces/msg/SetParametersResult")
        if bundle_path:
            try:
                self._load(bundle_path)
            except IktError as err:
                self.get_logger().error(f"bundle_path {bundle_path}: {err}")
                self.health.set_error(f"no bundle loaded: {err}")
        else:
            self.get_logger().warning("no bundle_path set: no predictions until it is set")
            self.health.set_error("no bundle loaded (set the bundle_path parameter)")

        prediction_cls = self.get_message("ikt_ros_msgs/msg/PropertyPrediction")
        self.publisher = self.create_publisher(prediction_cls, predictions_topic, reliable(10))
        self.belief_publisher = self.create_publisher(
            self.get_message("ikt_ros_msgs/msg/ObjectBelief"), beliefs_topic, reliable(10))
        self.subscription = self.create_subscription(
            self.get_message("ikt_ros_msgs/msg/TrialFeatures"), features_topic,
            self.health.guard(features_topic, self._on_features), reliable(10))
        self.features_topic = features_topic
        self.service = self.create_service(
            self.get_service("ikt_ros_msgs/srv/PredictProperties"), service_name,
            self.health.guard(f"service:{service_name}", self._on_request))
        self.add_on_set_parameters_callback(self.health.guard_parameters(self._on_parameters))
        self.add_post_set_parameters_callback(self._apply_parameters)

    def _declare(self, name: str, default: Any) -> Any:
        if name not in RUNTIME_PARAMETERS:
            self._startup_parameters.add(name)
        return declare_in_range(self, name, default, PARAMETER_RANGES)

    # -- bundle ----------------------------------------------------------------------------------

    def _plan_of(self, bundle: Bundle) -> ExplorationPlan:
        """The bundle's plan under the operator's overrides; :class:`ConfigError` for a
        policy that is not one of ``POLICIES``."""
        plan = ExplorationPlan.from_bundle(bundle)
        policy = checked_policy(self.policy)
        if policy:
            plan = with_policy(plan, policy)
        if self.stop_confidence > 0:
            plan = with_stop_confidence(plan, self.stop_confidence)
        return plan

    def _load(self, path: str, bundle: Bundle | None = None) -> None:
        bundle = bundle if bundle is not None else load_bundle(path)
        fusion = FusionModel.from_bundle(bundle)
        try:
            plan = self._plan_of(bundle)
        except ConfigError as err:  # a start-up value: the set-time check never lets one in
            self.get_logger().error(f"{err}; using the bundle's own policy")
            self.health.counters["refused parameter changes"] += 1
            self.policy = ""
            plan = self._plan_of(bundle)
        if self.sessions is None:
            self.sessions = SessionTable(fusion, plan, max_sessions=self.max_sessions,
                                         idle_timeout_s=self.idle_timeout_s,
                                         threshold=self.threshold)
        else:  # beliefs fused with the old bundle's classes and weights do not carry over
            closed = self.sessions.reset(fusion, plan, f"a new bundle was loaded ({path})")
            self.health.counters["object sessions closed (new bundle)"] += closed
        self.bundle = bundle
        self.health.clear_error()
        self.health.counters["bundle loads"] += 1
        manifest = bundle.manifest
        self.get_logger().info(
            f"bundle {path}: {manifest.get('method')} for {manifest.get('target_robot')}, "
            f"tasks {', '.join(bundle.tasks)}, {len(bundle.contexts())} contexts")
        for note in support_notes(manifest, short=True):
            self.get_logger().warning(f"bundle {path}: {note}")

    def _on_parameters(self, params: list[Any]) -> Any:
        """Validation phase: may refuse the set; changes nothing in use."""
        staged: dict[str, Bundle] = {}
        for p in params:
            try:
                if p.name == "bundle_path":
                    if not p.value:
                        raise BundleError("an empty bundle_path would unload the bundle")
                    staged[str(p.value)] = load_bundle(str(p.value))
                elif p.name == "exploration_policy":
                    checked_policy(p.value)
                elif p.name in self._startup_parameters:
                    raise ConfigError(f"{p.name}: read at start-up; restart the node")
            except IktError as err:
                self.get_logger().error(f"refusing {p.name}={p.value!r}: {err}; keeping the "
                                        "current value")
                self.health.counters["refused parameter changes"] += 1
                return self._result_cls(successful=False, reason=str(err))
        self._staged = staged
        return self._result_cls(successful=True, reason="")

    def _apply_parameters(self, params: list[Any]) -> None:
        """Apply phase (post-set): every callback accepted the set; put it in use."""
        staged, self._staged = self._staged, {}
        for p in params:
            if p.name == "bundle_path":
                path = str(p.value)
                self._load(path, staged.get(path))
            elif p.name == "confidence_threshold":
                self.threshold = float(p.value)
                if self.sessions is not None:
                    self.sessions.threshold = self.threshold
            elif p.name == "exploration_policy":
                self.policy = str(p.value)
            elif p.name == "stop_confidence":
                self.stop_confidence = float(p.value)
        if self.bundle is not None and self.sessions is not None and any(
                p.name in PLAN_PARAMETERS for p in params):
            self.sessions.plan = self._plan_of(self.bundle)

    # -- prediction ------------------------------------------------------------------------------

    def predict(self, received: ReceivedFeatures) -> Prediction:
        """The prediction of one trial's features; :class:`IktError` when impossible."""
        return self._predict(received)[0]

    def _predict(self, received: ReceivedFeatures, *, evidence: bool = False
                 ) -> tuple[Prediction, dict[str, dict[str, Any]] | None]:
        """:meth:`predict` and, with ``evidence``, the per-context distributions the belief
        fusion takes (:meth:`Bundle.context_probabilities`), computed together."""
        bundle = self.bundle
        if bundle is None:
            raise BundleError("no bundle loaded (set the bundle_path parameter)")
        features = received.features
        if not features.features:
            raise ModelError(f"trial {features.behavior}/{features.trial}: no features given "
                             "(ModalityFeatures list is empty)")
        if not features.behavior:
            raise ModelError("no behavior given: set TrialFeatures.behavior")
        probabilities = None
        if evidence:
            estimates, probabilities = bundle.predict_with_probabilities(
                features.behavior, features.features, config_hash=received.config_hash,
                threshold=self.threshold)
        else:
            estimates = bundle.predict(features.behavior, features.features,
                                       config_hash=received.config_hash,
                                       threshold=self.threshold)
        if not estimates:
            raise ModelError(f"behavior {features.behavior!r}: no task of the bundle uses the "
                             f"modalities given ({', '.join(features.features)})")
        contexts = tuple(k for k in bundle.contexts(features.behavior)
                         if context_of(k).modality in features.features)
        return Prediction(robot=features.robot, behavior=features.behavior, trial=features.trial,
                          object_label=features.object_label, stamp_ns=features.end_ns,
                          contexts=contexts, properties=estimates), probabilities

    def _on_features(self, msg: Any) -> None:
        received = trial_features_from_msg(msg)
        f = received.features
        self.latest = received
        key = (f.behavior, f.trial, f.object_label)
        self.cache.pop(key, None)
        self.cache[key] = received
        while len(self.cache) > self.cache_size:
            self.cache.popitem(last=False)
        prediction, probabilities = self._predict(received, evidence=True)
        self.publisher.publish(prediction_msg(prediction, lookup=self.get_message))
        self.health.counters["predictions published"] += 1
        if any(e.low_confidence for e in prediction.properties.values()):
            self.health.counters["low confidence predictions"] += 1
        assert probabilities is not None
        self._fuse(received, probabilities)

    def _fuse(self, received: ReceivedFeatures, probabilities: dict[str, dict[str, Any]]
              ) -> None:
        """Fuse the trial (its per-context distributions, :meth:`Bundle.context_probabilities`)
        into its object's session and publish the session's belief."""
        sessions = self.sessions
        assert sessions is not None  # predict() succeeded
        f = received.features
        evidence = TrialEvidence(behavior=f.behavior, t_ns=f.end_ns,
                                 probabilities=probabilities, trial=f.trial)
        session = sessions.add(evidence, object_id=f.object_id, object_label=f.object_label,
                               robot=f.robot)
        self.belief_publisher.publish(belief_msg(session.report(), gain_unit=sessions.plan.gain,
                                                 lookup=self.get_message))
        self.health.counters["beliefs published"] += 1

    # -- service ---------------------------------------------------------------------------------

    def _on_request(self, request: Any, response: Any) -> Any:
        if int(request.mode) == BELIEF:
            return self._on_belief_request(request, response)
        try:
            received = self._requested(request)
            prediction = self.predict(received)
        except IktError as err:
            response.success = False
            response.message = str(err)
            self.health.counters["service requests refused"] += 1
            return response
        response.success = True
        response.message = (f"{MODES[int(request.mode)]}: {prediction.behavior} trial "
                            f"{prediction.trial} predicted from {', '.join(prediction.contexts)}")
        response.prediction = prediction_msg(prediction, lookup=self.get_message)
        self.health.counters["service requests answered"] += 1
        return response

    def _on_belief_request(self, request: Any, response: Any) -> Any:
        key = str(getattr(request, "object_key", "") or "")
        label = str(request.object_label)
        try:
            if self.sessions is None:
                raise BundleError("no bundle loaded (set the bundle_path parameter)")
            session = self.sessions.find(key, label)
        except IktError as err:
            response.success = False
            response.message = f"BELIEF: {err}"
            self.health.counters["service requests refused"] += 1
            return response
        report = session.report()
        response.success = True
        response.message = (f"BELIEF: object {report.object_key} after "
                            f"{len(report.behaviors)} trials ({', '.join(report.behaviors)})"
                            + ("; done" if report.done else
                               f"; next {report.next_behavior}"))
        response.belief = belief_msg(report, gain_unit=self.sessions.plan.gain,
                                     lookup=self.get_message)
        self.health.counters["service requests answered"] += 1
        return response

    def _requested(self, request: Any) -> ReceivedFeatures:
        mode = int(request.mode)
        if mode == GIVEN:
            received = trial_features_from_msg(request.features)
            if not received.features.behavior and request.behavior:
                f = received.features
                record = TrialFeatures(robot=f.robot, behavior=str(request.behavior),
                                       object_label=f.object_label, trial=f.trial,
                                       start_ns=f.start_ns, end_ns=f.end_ns, features=f.features,
                                       object_id=f.object_id)
                received = ReceivedFeatures(record, received.config_hash, received.methods,
                                            received.shapes)
            return received
        if mode == LATEST:
            if self.latest is None:
                raise ModelError(f"no trial received yet on {self.features_topic}")
            return self.latest
        if mode == NAMED:
            behavior, trial, label = str(request.behavior), int(request.trial), \
                str(request.object_label)
            for (b, t, o), received in reversed(self.cache.items()):
                if b == behavior and t == trial and (not label or o == label):
                    return received
            known = ", ".join(f"{b}/{t}" + (f"/{o}" if o else "") for b, t, o in self.cache)
            raise ModelError(f"no trial {behavior}/{trial}" + (f"/{label}" if label else "")
                             + f" among the last {len(self.cache)} received"
                             + (f" ({known})" if known and len(self.cache) <= 10 else ""))
        raise ModelError(f"mode {mode}: expected GIVEN (0), LATEST (1), NAMED (2) or BELIEF (3)")

    def _report(self) -> list[tuple[str, object]]:
        bundle = self.bundle
        if bundle is None:
            return [("bundle", "none")]
        out: list[tuple[str, object]] = [
            ("bundle", str(bundle.path)),
            ("bundle target robot", bundle.manifest.get("target_robot"))]
        if self.sessions is not None:
            counts = self.sessions.counts
            out += [("object sessions open", len(self.sessions)),
                    ("object sessions opened", counts["opened"]),
                    ("object sessions idled out", counts["idled out"]),
                    ("object sessions evicted (cap)", counts["evicted"])]
        return out


def main(args: list[str] | None = None) -> None:
    """``ros2 run ikt_ros transfer_node``."""
    from ikt_ros.runtime.rclpy_host import spin

    spin(TransferNode, args)
