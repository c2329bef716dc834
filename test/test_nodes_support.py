"""Builders shared by the node and replay tests: simulated UR5 bags and small bundles.

Everything is seeded and built once per test session (cached by path under pytest's base
temporary folder), so test_nodes*.py and test_replay*.py share the same bag and bundles.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from ikt_ros.bundle import build_bundle
from ikt_ros.config import FeatureConfig, load_profile
from ikt_ros.dataset import FeatureDataset
from ikt_ros.features.extractor import extract_features
from ikt_ros.io import convert, schemas
from ikt_ros.io.bags import BagReader, BagWriter
from ikt_ros.records import BehaviorEventRecord, Context, EventPhase, WrenchSample
from ikt_ros.sim.bag import write_bag
from ikt_ros.sim.session import select_objects, simulate, simulate_trials
from ikt_ros.transfer import TransferOptions, train_transfer

ROBOT = "ur5"
OBJECTS = select_objects(4, 0)
BEHAVIORS = ("shake", "drop", "push")
SEED = 5
TASKS = ("weight", "content")


def profile() -> Any:
    """The UR5 robot profile."""
    return load_profile(ROBOT)


def sim_bag(base: Path, *, seed: int = SEED, trials: int = 1) -> Path:
    """A simulated UR5 session (4 objects x 3 behaviors x ``trials``) as an MCAP bag."""
    path = base / f"sim-{ROBOT}-{seed}-{trials}"
    if not path.exists():
        segments = simulate(ROBOT, OBJECTS, BEHAVIORS, trials, seed)
        write_bag(path, load_profile(ROBOT), segments)
    return path


def events_of(bag: Path) -> list[BehaviorEventRecord]:
    """The behavior events of a bag, in order."""
    topic = load_profile(ROBOT).topics.events
    with BagReader(bag) as reader:
        return [convert.behavior_event_to_record(m.msg) for m in reader.messages([topic])]


def _dataset(config: FeatureConfig, rows: dict[Context, list[tuple[Any, str, int]]]) -> Any:
    ds = FeatureDataset()
    ds.add_robot(ROBOT, config)
    for context, items in rows.items():
        ds.add(ROBOT, context, np.stack([x for x, _, _ in items]), [o for _, o, _ in items],
               [t for _, _, t in items])
    return ds


def _train(ds: Any, config: FeatureConfig, path: Path) -> Path:
    pairs = [(c, c) for c in ds.contexts(ROBOT)]
    models = {task: train_transfer(TransferOptions(method="baseline", task=task, seed=0), ds,
                                   ROBOT, list(OBJECTS), pairs) for task in TASKS}
    bundle = build_bundle(models, target_robot=ROBOT, target_config=config, source_robot=None,
                          source_config=None, target_objects=list(OBJECTS))
    bundle.save(path)
    return path


def sim_bundle(base: Path) -> Path:
    """A baseline bundle trained on features of simulated trials (the bag's seed, 2 trials)."""
    path = base / "bundle-sim"
    if path.exists():
        return path
    config = load_profile(ROBOT).features
    rows: dict[Context, list[tuple[Any, str, int]]] = {}
    for trial in simulate_trials(ROBOT, OBJECTS, BEHAVIORS, 2, SEED):
        features = extract_features(trial, config)
        for modality, vector in features.features.items():
            rows.setdefault(Context(trial.behavior, modality), []).append(
                (vector, trial.object_label, trial.trial))
    return _train(_dataset(config, rows), config, path)


def synthetic_bundle(base: Path, name: str = "bundle-synthetic", *, seed: int = 0,
                     behaviors: tuple[str, ...] = BEHAVIORS) -> Path:
    """A baseline bundle on seeded random features with the UR5's dimensions and hash."""
    path = base / name
    if path.exists():
        return path
    config = load_profile(ROBOT).features
    rng = np.random.default_rng(seed)
    rows: dict[Context, list[tuple[Any, str, int]]] = {}
    for behavior in behaviors:
        for modality, dim in config.dims().items():
            for obj in OBJECTS:
                mean = rng.normal(size=dim)
                for trial in range(3):
                    rows.setdefault(Context(behavior, modality), []).append(
                        (mean + 0.1 * rng.normal(size=dim), obj, trial))
    return _train(_dataset(config, rows), config, path)


def malformed_messages(bag: Path) -> list[tuple[str, str, int, Any]]:
    """One malformed message per input topic, stamped inside the second trial of ``bag``."""
    prof = load_profile(ROBOT)
    topics = prof.topics
    events = events_of(bag)
    start, end = events[2].t_ns, events[3].t_ns  # the second trial
    t = (start + end) // 2
    joint = schemas.msg_class("sensor_msgs/msg/JointState")
    names = list(prof.joints)
    bad_joint = joint(header=convert.header_msg(t), name=names,
                      position=np.zeros(len(names)), velocity=np.zeros(len(names)),
                      effort=np.zeros(len(names) + 1))
    # opus: an unusable coding (mp3 is decoded since issue 12)
    info = schemas.msg_class("audio_common_msgs/msg/AudioInfo")(
        channels=1, sample_rate=16000, sample_format="S16LE", bitrate=0, coding_format="opus")
    nan = np.array([math.nan, 0.0, 0.0])
    wrench = convert.wrench_msg(WrenchSample(t_ns=t + 1, force=nan, torque=np.zeros(3)))
    event = convert.behavior_event_msg(BehaviorEventRecord(
        t_ns=end + 100_000_000, robot=ROBOT, behavior="shake", object_label="", trial=0,
        phase=EventPhase.START))
    event.phase = 7
    return [
        (topics.joint_states, "sensor_msgs/msg/JointState", t, bad_joint),
        (topics.audio_info, "audio_common_msgs/msg/AudioInfo", t + 2, info),
        (topics.wrench, "geometry_msgs/msg/WrenchStamped", t + 1, wrench),
        (topics.events, "ikt_ros_msgs/msg/BehaviorEvent", end + 100_000_000, event),
    ]


def copy_bag_with(src: Path, dst: Path, extra: list[tuple[str, str, int, Any]]) -> Path:
    """``src`` plus the ``extra`` (topic, msgtype, t_ns, msg) messages, written to ``dst``."""
    if dst.exists():
        return dst
    with BagReader(src) as reader, BagWriter(dst, "mcap") as writer:
        for topic, info in reader.topics.items():
            writer.add_topic(topic, info.msgtype)
        for m in reader.messages():
            writer.write(m.topic, m.t_ns, m.msg)
        for topic, _, t_ns, msg in extra:
            writer.write(topic, t_ns, msg)
    return dst
