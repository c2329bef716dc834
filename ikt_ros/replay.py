"""Offline replay: a bag through bag_replay -> feature_extractor -> transfer_node, in one process.

::

    result = replay("run1/", "bundle/", "ur5", out="predictions.jsonl", mcap="replay.mcap",
                    beliefs="beliefs.jsonl")
    print(result.summary())
    result.predictions          # [records.Prediction], one per completed trial, in bag order
    result.beliefs              # [belief.BeliefReport], one per trial per object, in bag order

    pipe = pipeline("run1/", "bundle/")     # the same, step by step: pipe.run(), then e.g.
    pipe.host.call_service("/predict_properties", request)

The three nodes are the ROS nodes themselves, run by an :class:`~ikt_ros.runtime.OfflineHost`
on the bag's clock (``use_sim_time`` for the consumers, ``/clock`` from bag_replay, ``rate`` 0
by default: as fast as possible). A recorder node collects every ``PropertyPrediction``
(``out``: one JSON line each, see :func:`~ikt_ros.runtime.interfaces.prediction_to_dict`), the
``TrialFeatures``, ``PropertyPrediction`` and ``ObjectBelief`` messages (``mcap``: a bare
``.mcap`` file when the name ends so, else a rosbag2 folder; viewable in Foxglove), every
``ObjectBelief`` (``beliefs``: one JSON line each, :meth:`~ikt_ros.belief.BeliefReport.to_dict`)
and the nodes' ``/diagnostics``.

Parameters: the ``params`` file (``ros__parameters`` per node, as for ``ros2 run``), then
``parameters`` (per node name), then what the arguments fix (bag, bundle, robot, rate, clocks).
The robot profile defaults to the bundle's target robot.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ikt_ros.belief import BeliefReport
from ikt_ros.catalogue import task_label
from ikt_ros.errors import BagError, BundleError, ConfigError
from ikt_ros.files import read_bounded
from ikt_ros.io.bags import BagWriter
from ikt_ros.io.outputs import claim_file, staged_path, write_file_atomic
from ikt_ros.limits import MAX_JSON_BYTES
from ikt_ros.nodes.bag_replay import BagReplay
from ikt_ros.nodes.feature_extractor import FeatureExtractor
from ikt_ros.nodes.transfer_node import TransferNode
from ikt_ros.records import Prediction
from ikt_ros.runtime.health import DIAGNOSTICS_TOPIC
from ikt_ros.runtime.interfaces import belief_from_msg, prediction_from_msg, prediction_to_dict
from ikt_ros.runtime.messages import msgtype_of
from ikt_ros.runtime.node import NodeBase
from ikt_ros.runtime.offline import OfflineHost
from ikt_ros.runtime.params import ParamEntry
from ikt_ros.runtime.qos import reliable

__all__ = ["Pipeline", "Recorder", "ReplayResult", "pipeline", "replay"]

PathLike = str | os.PathLike[str]

OFFLINE_STEP_S = 0.25
"""Bag time per bag_replay tick in :func:`pipeline` (unless set; at most half the extractor's
``reorder_window_s``, at least bag_replay's default :data:`DEFAULT_STEP_S`)."""
DEFAULT_STEP_S = 0.05


class Recorder(NodeBase):
    """Offline helper node: keeps (and optionally writes) features, predictions, diagnostics."""

    NODE_NAME = "replay_recorder"

    def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.features_topic = self.declare_parameter("features_topic", "/ikt/trial_features").value
        self.predictions_topic = self.declare_parameter("predictions_topic",
                                                        "/ikt/predictions").value
        self.beliefs_topic = self.declare_parameter("beliefs_topic", "/ikt/object_beliefs").value
        self.features: list[Any] = []
        self.predictions: list[Any] = []
        self.beliefs: list[Any] = []
        self.diagnostics: dict[str, Any] = {}
        self.writer: BagWriter | None = None
        for topic, msgtype, store in (
            (self.features_topic, "ikt_ros_msgs/msg/TrialFeatures", self.features),
            (self.predictions_topic, "ikt_ros_msgs/msg/PropertyPrediction", self.predictions),
            (self.beliefs_topic, "ikt_ros_msgs/msg/ObjectBelief", self.beliefs),
        ):
            self.create_subscription(self.get_message(msgtype), topic,
                                     self._keeper(topic, store), reliable(1000))
        self.create_subscription(self.get_message("diagnostic_msgs/msg/DiagnosticArray"),
                                 DIAGNOSTICS_TOPIC, self._on_diagnostics, reliable(1000))

    def _keeper(self, topic: str, store: list[Any]) -> Any:
        def keep(msg: Any) -> None:
            store.append(msg)
            if self.writer is not None:
                if topic not in self.writer.topics:
                    self.writer.add_topic(topic, msgtype_of(msg))
                stamp = msg.header.stamp
                self.writer.write(topic, int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec),
                                  msg)

        return keep

    def _on_diagnostics(self, msg: Any) -> None:
        for status in msg.status:
            self.diagnostics[str(status.name)] = status


@dataclass
class ReplayResult:
    """What a replay produced; :meth:`summary` prints it."""

    bag: Path
    bundle: Path
    robot: str
    predictions: list[Prediction]
    trials: int
    features: int
    accuracy: dict[str, float]
    labeled: dict[str, int]
    rejected: dict[str, dict[str, int]]
    segmentation: dict[str, int]
    played: dict[str, int]
    dropped: dict[str, int]
    elapsed_s: float
    out: Path | None = None
    mcap: Path | None = None
    diagnostics: dict[str, dict[str, str]] = field(default_factory=dict)
    beliefs: list[BeliefReport] = field(default_factory=list)
    beliefs_out: Path | None = None

    @property
    def lost_trials(self) -> int:
        """Started trials (behavior START events) that gave no prediction."""
        return _lost(self)

    def lost_description(self) -> str:
        """``"3 of 32 trials gave no prediction (overlong 2; ...)"``."""
        return _lost_description(self)

    def summary(self) -> str:
        """A few lines for the terminal."""
        lines = [f"replay {self.bag}: {self.trials} trials, {self.features} feature messages, "
                 f"{len(self.predictions)} predictions (robot {self.robot}, bundle "
                 f"{self.bundle}), {sum(self.played.values())} messages in {self.elapsed_s:.1f} s"]
        if self.accuracy:
            lines.append("  accuracy: " + ", ".join(
                f"{task} {acc:.3f} ({self.labeled[task]} labeled)"
                for task, acc in self.accuracy.items()))
        elif self.predictions:
            lines.append("  accuracy: no catalogue labels in the bag")
        if self.rejected:
            lines.append("  rejected messages:")
            for topic, causes in self.rejected.items():
                lines.append(f"    {topic}: " + ", ".join(f"{c} {n}" for c, n in causes.items()))
        else:
            lines.append("  rejected messages: none")
        if self.dropped:
            lines.append("  dropped from full queues: " + ", ".join(
                f"{k} {n}" for k, n in self.dropped.items()))
        lines.append("  segmentation: " + (", ".join(
            f"{k} {n}" for k, n in self.segmentation.items()) or "no behavior event"))
        if self.lost_trials:
            lines.append(f"  lost: {self.lost_description()}")
        if self.beliefs:
            keys = {b.object_key for b in self.beliefs}
            done = {b.object_key for b in self.beliefs if b.done}
            lines.append(f"  object beliefs: {len(self.beliefs)} for {len(keys)} objects "
                         f"({len(done)} done)")
        for label, path in (("predictions", self.out), ("mcap", self.mcap),
                            ("beliefs", self.beliefs_out)):
            if path is not None:
                lines.append(f"  wrote {label}: {path}")
        return "\n".join(lines)


TRIAL_OUTCOMES = ("emitted", "restarted", "mismatched_end", "zero_length", "overlong",
                  "oversized", "unfinished", "reset")
"""Segmentation outcomes that end a started trial (``aborted``: the robot gave it up)."""


def _lost(result: ReplayResult) -> int:
    started = sum(result.segmentation.get(k, 0) for k in TRIAL_OUTCOMES)
    if not started:  # every event of another robot (a bundle or --robot for the wrong one)
        return result.segmentation.get("foreign_robot", 0)
    # The END stamp tells trials apart where labels and indices repeat (an unlabeled run).
    predicted = len({(p.behavior, p.object_label, p.trial, p.stamp_ns)
                     for p in result.predictions})
    return max(0, started - predicted)


def _lost_description(result: ReplayResult) -> str:
    started = sum(result.segmentation.get(k, 0) for k in TRIAL_OUTCOMES)
    if not started:
        return (f"no trial of robot {result.robot}: all {_lost(result)} behavior events are of "
                "another robot (give the bag's robot profile with --robot, and its bundle)")
    causes = [f"{k} {result.segmentation[k]}" for k in TRIAL_OUTCOMES[1:]
              if result.segmentation.get(k)]
    unpredicted = result.trials - len(result.predictions)
    if unpredicted > 0:
        causes.append(f"{unpredicted} cut trials without a prediction (features or model "
                      "refused them: see the rejected messages)")
    return (f"{_lost(result)} of {started} trials gave no prediction"
            + (f" ({'; '.join(causes)})" if causes else ""))


def _accuracy(predictions: list[Prediction]) -> tuple[dict[str, float], dict[str, int]]:
    correct: Counter[str] = Counter()
    labeled: Counter[str] = Counter()
    for pred in predictions:
        if not pred.object_label:
            continue
        for task, est in pred.properties.items():
            try:
                truth = task_label(pred.object_label, task)
            except ConfigError:  # not a catalogue name, or not a catalogue task
                continue
            labeled[task] += 1
            correct[task] += int(est.label == truth)
    return ({t: correct[t] / labeled[t] for t in sorted(labeled)}, dict(sorted(labeled.items())))


def _merge_rejected(*healths: Any) -> dict[str, dict[str, int]]:
    merged: dict[str, Counter[str]] = {}
    for health in healths:
        for topic, causes in health.rejected.items():
            merged.setdefault(topic, Counter()).update(causes)
    return {t: dict(sorted(c.items())) for t, c in sorted(merged.items())}


def _open_mcap(staged: Path) -> BagWriter:
    """A writer for the staged output: a rosbag2 folder beside it for a bare .mcap file."""
    folder = staged.with_name(f"{staged.name}.bag") if staged.suffix == ".mcap" else staged
    writer = BagWriter(folder, "mcap")
    writer.open()
    return writer


def _finish_mcap(writer: BagWriter, staged: Path) -> None:
    """Close ``writer`` (the MCAP gets its summary) and leave the result at ``staged``."""
    writer.close()
    if writer.path == staged:
        return
    (inner,) = writer.path.glob("*.mcap")
    os.replace(inner, staged)
    shutil.rmtree(writer.path, ignore_errors=True)


@dataclass
class Pipeline:
    """The offline host and its four nodes, built by :func:`pipeline` (not yet run)."""

    host: OfflineHost
    player: BagReplay
    extractor: FeatureExtractor
    transfer: TransferNode
    recorder: Recorder

    def run(self) -> None:
        """Play the whole bag, then flush the nodes and collect their final diagnostics."""
        self.host.run()
        self.host.flush()
        self.diagnostics()

    def diagnostics(self) -> dict[str, dict[str, str]]:
        """Publish every node's ``/diagnostics`` now; ``{status name: {key: value}}``."""
        for node in (self.player, self.extractor, self.transfer):
            node.health.publish()
        self.host.spin_until_idle()
        return {name: {kv.key: kv.value for kv in status.values}
                for name, status in sorted(self.recorder.diagnostics.items())}

    def predictions(self) -> list[Prediction]:
        """The predictions published so far, in order."""
        return [prediction_from_msg(m) for m in self.recorder.predictions]

    def beliefs(self) -> list[BeliefReport]:
        """The object beliefs published so far, in order (one per trial per object)."""
        return [belief_from_msg(m) for m in self.recorder.beliefs]


def pipeline(
    bag: PathLike,
    bundle: PathLike,
    profile: str | None = None,
    *,
    params: PathLike | None = None,
    parameters: dict[str, dict[str, Any]] | None = None,
    rate: float = 0.0,
) -> Pipeline:
    """The replay pipeline of :func:`replay`, ready to :meth:`~Pipeline.run`.

    Keep the host to call ``host.call_service("/predict_properties", ...)`` or
    ``host.set_parameters(...)`` before or after the run. Raises like :func:`replay`.
    """
    robot = profile or _bundle_robot(Path(bundle))
    overrides: dict[str, dict[str, Any]] = {k: dict(v) for k, v in (parameters or {}).items()}
    fixed = {
        "bag_replay": {"bag_path": str(bag), "rate": float(rate), "loop": False,
                       "exit_on_end": True, "use_sim_time": False},
        "feature_extractor": {"robot_profile": robot, "use_sim_time": True},
        "transfer_node": {"bundle_path": str(bundle), "use_sim_time": True},
    }
    for name, values in fixed.items():
        overrides.setdefault(name, {}).update(values)
    host = OfflineHost(params_files=[params] if params else [], parameters=overrides)
    transfer = host.add_node(TransferNode)
    if transfer.bundle is None:
        raise BundleError(transfer.health.error.removeprefix("no bundle loaded: "))
    extractor = host.add_node(FeatureExtractor)
    recorder = host.add_node(Recorder, parameters={
        "features_topic": extractor.get_parameter("features_topic").value,
        "predictions_topic": transfer.get_parameter("predictions_topic").value,
        "beliefs_topic": transfer.get_parameter("beliefs_topic").value,
        "use_sim_time": True,
    })
    # As fast as possible, each tick plays a longer step of bag time than bag_replay's default
    # (0.05 s): the per-tick work (clock, timers, one delivery per topic) is then paid ~5x less
    # often. A tick may deliver the topics' messages in another order than their stamps, by up
    # to a step, so the step stays at half the extractor's reorder window (never below the
    # default). The sim-time timers (the extractor's advance) then fire once per tick, as rcl's
    # do when the clock jumps past several periods (rcl/src/rcl/timer.c, rcl_timer_call: the
    # next call time moves ahead by as many periods as were missed). Lowest precedence: a
    # params file or ``parameters`` entry for step_s wins.
    step = max(DEFAULT_STEP_S, min(OFFLINE_STEP_S, extractor.segmenter.reorder_window_s / 2))
    host.param_entries.insert(0, ParamEntry(BagReplay.NODE_NAME, {"step_s": step},
                                            "ikt_ros.replay"))
    player = host.add_node(BagReplay)
    if player.failure is not None:
        raise player.failure  # its class gives the exit code (a damaged bag: data lost, 6)
    if player.error:
        raise BagError(player.error)
    return Pipeline(host, player, extractor, transfer, recorder)


def replay(
    bag: PathLike,
    bundle: PathLike,
    profile: str | None = None,
    *,
    out: PathLike | None = None,
    mcap: PathLike | None = None,
    params: PathLike | None = None,
    parameters: dict[str, dict[str, Any]] | None = None,
    rate: float = 0.0,
    beliefs: PathLike | None = None,
) -> ReplayResult:
    """Replay ``bag`` through the three nodes with ``bundle``; see the module docstring.

    Raises :class:`BagError` / :class:`BundleError` / :class:`ConfigError` when the bag, the
    bundle, the profile or a parameter is unusable (before anything is played).
    """
    started = time.perf_counter()
    # Both outputs are claimed before anything is played and appear only when complete
    # (the MCAP with its summary): an interrupted replay leaves neither (io/outputs.py).
    mcap_path = claim_file(mcap, overwrite=False, flag="--mcap") if mcap is not None else None
    out_path = claim_file(out, overwrite=False, flag="--out") if out is not None else None
    beliefs_path = (claim_file(beliefs, overwrite=False, flag="--beliefs")
                    if beliefs is not None else None)
    pipe = pipeline(bag, bundle, profile, params=params, parameters=parameters, rate=rate)
    recorder = pipe.recorder
    with contextlib.ExitStack() as outputs:
        if mcap_path is not None:
            mcap_path.parent.mkdir(parents=True, exist_ok=True)
            staged = outputs.enter_context(staged_path(mcap_path, flag="--mcap"))
            recorder.writer = _open_mcap(staged)
            outputs.callback(_close_quietly, recorder)
        pipe.run()
        if recorder.writer is not None:
            _finish_mcap(recorder.writer, staged)
            recorder.writer = None
    predictions = pipe.predictions()
    if out_path is not None:
        out_path.parent.mkdir(parents=True, exist_ok=True)
        write_file_atomic(out_path, "".join(json.dumps(prediction_to_dict(pred)) + "\n"
                                            for pred in predictions))
    reports = pipe.beliefs()
    if beliefs_path is not None:
        beliefs_path.parent.mkdir(parents=True, exist_ok=True)
        write_file_atomic(beliefs_path, "".join(json.dumps(belief.to_dict()) + "\n"
                                                for belief in reports))
    accuracy, labeled = _accuracy(predictions)
    extractor, player = pipe.extractor, pipe.player
    report = extractor.segmenter.report
    result = ReplayResult(
        bag=Path(bag), bundle=Path(bundle), robot=extractor.profile.name,
        predictions=predictions, trials=report.count("emitted"),
        features=len(recorder.features), accuracy=accuracy, labeled=labeled,
        rejected=_merge_rejected(player.health, extractor.health, pipe.transfer.health),
        segmentation=report.summary(), played=dict(sorted(player.played.items())),
        dropped={f"{t} ({n})": c for (t, n), c in sorted(pipe.host.dropped.items())},
        elapsed_s=time.perf_counter() - started, out=out_path, mcap=mcap_path,
        diagnostics={name: {kv.key: kv.value for kv in status.values}
                     for name, status in sorted(recorder.diagnostics.items())},
        beliefs=reports, beliefs_out=beliefs_path,
    )
    pipe.host.shutdown()
    return result


def _close_quietly(recorder: Recorder) -> None:
    """Close an MCAP writer left open by a failed run (its staged file is discarded)."""
    writer, recorder.writer = recorder.writer, None
    if writer is not None:
        with contextlib.suppress(Exception):
            writer.close()


def _bundle_robot(bundle: Path) -> str:
    """The target robot named in a bundle's manifest (the default profile)."""
    try:
        manifest = json.loads(read_bounded(bundle / "manifest.json", MAX_JSON_BYTES,
                                           error=BundleError, what="bundle manifest"))
        robot = manifest["target_robot"]
    except BundleError:
        raise
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise BundleError(f"{bundle}: cannot read the target robot from its manifest ({err}); "
                          "give the robot profile") from err
    if not isinstance(robot, str) or not robot:
        raise BundleError(f"{bundle}: the manifest names no target robot; give the profile")
    return robot
