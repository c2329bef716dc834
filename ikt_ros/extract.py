"""Bags -> feature dataset: the offline extraction pipeline behind ``ikt extract``.

::

    profile = load_profile("ur5")
    dataset, summary = extract_bags(["session.mcap"], profile)             # events in the bag
    dataset, summary = extract_bags(["ft.bag"], profile, trial_table="trials.csv",
                                    topics={"wrench": "/wrist_right_ft"})
    dataset.save("ur5_features")
    print("\\n".join(summary.lines()))

For each bag, in the order given: check its topics (:func:`ikt_ros.extract_stream.plan_bag`),
stream its messages through the converters (:class:`~ikt_ros.extract_stream.RecordStream`), merge
them in stamp order with the trial table's events when one is given, cut trials with a fresh
:class:`~ikt_ros.segmentation.Segmenter` (so a trial cannot span two bags), compute each trial's
features (:func:`~ikt_ros.features.extractor.extract_trial`) and keep one row per trial and
context ``<behavior>-<modality>``. Memory is bounded by one trial plus the reorder window; the
rows themselves (a few hundred floats per trial) are the only thing that grows.

Rules (everything skipped is counted in the :class:`~ikt_ros.extract_report.ExtractionSummary`):

- The dataset robot is ``profile.name``, its feature config ``profile.features``; object = the
  event's (or table row's) object label. A trial with an empty label is skipped (``unlabeled``):
  the store needs object names.
- Events come from the bag's events topic, or from the trial table when one is given; the table
  then takes precedence and the bag's events are not read (a note says so).
- A trial contributes rows to the contexts of the modalities it has: a bag with only a wrench
  topic gives ``<behavior>-force`` rows and nothing else. A modality without samples or whose
  features fail is counted (``modalities`` / ``feature_errors``); a trial with no row at all is
  skipped (``no sensor data`` / ``no features``).
- With a trial table and several bags, every bag gets every row; a row without any sample in a
  bag is simply not in that bag, and only rows with data in no bag are skipped (``no sensor
  data``).
- A damaged bag raises :class:`DataLossError`; with ``recover=True`` its intact part is
  extracted and every damaged place is listed in ``summary.data_loss`` with the messages it
  cost (``ikt extract --recover`` then exits 6: the dataset is written but incomplete).
- The same (behavior, object, trial) twice -- within a bag or across bags -- raises
  :class:`DatasetError` naming both bags (``on_duplicate="error"``, the default), or keeps the
  first and counts the later one as ``duplicate`` (``on_duplicate="keep-first"``).
"""

from __future__ import annotations

import os
import time
from collections import defaultdict
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, Protocol

import numpy as np

from ikt_ros.config import RobotProfile
from ikt_ros.dataset import FeatureDataset
from ikt_ros.errors import ConfigError, DatasetError
from ikt_ros.extract_batch import BatchRecordStream
from ikt_ros.extract_report import BagResult, ExtractionSummary
from ikt_ros.extract_stream import MODALITY_OF, RecordStream, plan_bag, resolve_topics
from ikt_ros.features.extractor import extract_trial
from ikt_ros.io.bags import BagReader, PathLike
from ikt_ros.records import BehaviorEventRecord, Context, F64Array, Trial
from ikt_ros.segmentation import (
    Outcome,
    OutcomeKind,
    Segmenter,
    StreamItem,
    flat_modalities,
    merge_by_stamp,
    segment_stream,
)
from ikt_ros.trial_table import load_trial_events

__all__ = ["OnDuplicate", "ProgressBar", "extract_bags"]

OnDuplicate = Literal["error", "keep-first"]
"""What to do with a second trial of the same (behavior, object, trial)."""

DEFAULT_REORDER_WINDOW_S = 1.0
"""How far out of stamp order records may be in a bag (log time vs header stamp latency)."""

TIME_JUMP_S = 5.0
"""A START this far behind the newest stamp means the clock jumped back: segmentation restarts."""

_MISSING = "missing from trial"  # extract_trial's reason for a modality without samples


class ProgressBar(Protocol):
    """The part of ``tqdm`` the pipeline uses (total messages, then increments)."""

    def reset(self, total: int | None = None) -> None:
        """Start over with ``total`` steps."""

    def update(self, n: int = 1) -> object:
        """Advance by ``n`` messages."""

    def set_description(self, desc: str | None = None) -> None:
        """Show which bag is being read."""


Key = tuple[str, str, int]  # (behavior, object label, trial index)


@dataclass
class _Rows:
    """Feature rows collected per context: vectors ``(D,)``, object labels, trial indices."""

    X: list[F64Array] = field(default_factory=list)
    objects: list[str] = field(default_factory=list)
    trials: list[int] = field(default_factory=list)


class _Collector:
    """Turns emitted trials into rows, enforcing the rules of the module docstring."""

    def __init__(self, profile: RobotProfile, summary: ExtractionSummary,
                 on_duplicate: OnDuplicate, with_table: bool) -> None:
        self.profile, self.summary = profile, summary
        self.on_duplicate, self.with_table = on_duplicate, with_table
        self.rows: dict[Context, _Rows] = defaultdict(_Rows)
        self.seen: dict[Key, tuple[str, int]] = {}  # key -> (bag, start_ns) of its rows
        self.empty: dict[Key, str] = {}  # table rows without data so far -> first example
        self.absent: set[str] = set()  # modalities whose topic the current bag lacks

    def add(self, trial: Trial, bag: str) -> None:
        key: Key = (trial.behavior, trial.object_label, int(trial.trial))
        where = f"{trial.behavior}/{trial.object_label or '?'}/{trial.trial} in {bag}"
        summary = self.summary
        if not trial.object_label:
            summary.skipped.add("unlabeled", f"{where} (empty object label)")
            return
        result = extract_trial(trial, self.profile.features)
        skipped = dict(result.skipped)
        features: dict[str, F64Array] = {}
        for modality, vector in result.features.features.items():
            if np.all(np.isfinite(vector)):
                features[modality] = vector
            else:
                skipped[modality] = f"{where}, {modality}: non-finite feature values"
        if not features:
            no_data = all(r == _MISSING for r in skipped.values())
            if self.with_table and no_data:
                self.empty.setdefault(key, f"{where} (no samples between START and END)")
                return
            summary.skipped.add("no sensor data" if no_data else "no features",
                                f"{where}: " + "; ".join(f"{m}: {r}" for m, r in skipped.items()))
            return
        if not self._unique(key, bag, trial):
            return
        for modality, reason in skipped.items():
            if reason == _MISSING and modality in self.absent:
                self.summary.unrecorded[modality] += 1
            elif reason == _MISSING:
                self.summary.modalities.add(f"{modality}: no samples in trial", where)
            else:
                self.summary.feature_errors.add(modality, reason)
        for modality in flat_modalities(trial):
            if modality in features:
                summary.flat_lined.add(modality, where)
        for modality, vector in features.items():
            rows = self.rows[Context(trial.behavior, modality)]
            rows.X.append(vector)
            rows.objects.append(trial.object_label)
            rows.trials.append(int(trial.trial))
            summary.rows[f"{trial.behavior}-{modality}"] += 1
        summary.trials[trial.behavior] += 1

    def _unique(self, key: Key, bag: str, trial: Trial) -> bool:
        first = self.seen.get(key)
        if first is None:
            self.seen[key] = (bag, trial.start_ns)
            self.empty.pop(key, None)
            return True
        first_bag, first_start = first
        text = (f"{trial.behavior}/{trial.object_label}/trial {trial.trial} twice: in "
                f"{first_bag} (start {first_start / 1e9:.3f} s) and in {bag} "
                f"(start {trial.start_ns / 1e9:.3f} s)")
        if self.on_duplicate == "error":
            raise DatasetError(f"{text}; give each trial a unique (behavior, object, trial) or "
                               "keep the first with --on-duplicate keep-first")
        self.summary.skipped.add("duplicate", text)
        return False

    def finish(self) -> FeatureDataset:
        for example in self.empty.values():
            self.summary.skipped.add("no sensor data", example)
        dataset = FeatureDataset()
        dataset.add_robot(self.profile.name, self.profile.features)
        for context in sorted(self.rows):
            rows = self.rows[context]
            dataset.add(self.profile.name, context, np.stack(rows.X), rows.objects, rows.trials)
        return dataset


def _segmentation_hook(summary: ExtractionSummary, bag: str) -> Callable[[Outcome], None]:
    def hook(outcome: Outcome) -> None:
        if outcome.kind is not OutcomeKind.EMITTED:
            summary.segmentation.add(
                outcome.kind.value,
                f"{outcome.behavior}/{outcome.object_label or '?'}/{outcome.trial} in {bag}: "
                f"{outcome.reason}",
            )
    return hook


def _events(
    trial_table: PathLike | Sequence[BehaviorEventRecord] | None, profile: RobotProfile
) -> list[BehaviorEventRecord] | None:
    if trial_table is None:
        return None
    if isinstance(trial_table, (str, os.PathLike)):
        return load_trial_events(Path(trial_table), robot=profile.name)
    events = sorted(trial_table, key=lambda e: int(e.t_ns))
    if not events:
        raise ConfigError("trial table: no events given")
    return events


def extract_bags(
    paths: Iterable[PathLike],
    profile: RobotProfile,
    trial_table: PathLike | Sequence[BehaviorEventRecord] | None = None,
    topics: Mapping[str, str] | None = None,
    *,
    on_duplicate: OnDuplicate = "error",
    reorder_window_s: float = DEFAULT_REORDER_WINDOW_S,
    max_trial_s: float | None = None,
    progress: ProgressBar | None = None,
    recover: bool = False,
    batch: bool = True,
) -> tuple[FeatureDataset, ExtractionSummary]:
    """Extract the feature dataset of ``profile``'s robot from ``paths`` (module docstring).

    :param paths: bags: rosbag2 directories, ``.mcap`` / ``.db3`` files or ROS 1 ``.bag`` files.
    :param profile: the robot profile (topics, joint order, feature configuration).
    :param trial_table: a trial-table CSV (:mod:`ikt_ros.trial_table`) or its events; replaces
        the bags' behavior events.
    :param topics: stream key -> topic overrides (``{"wrench": "/wrist_right_ft"}``); ``""``
        turns a stream off. Keys: joint_states, wrench, audio, audio_info, events.
    :param on_duplicate: ``"error"`` or ``"keep-first"`` for a repeated (behavior, object, trial).
    :param reorder_window_s: how far out of stamp order records may arrive (s).
    :param max_trial_s: longest accepted trial (s); default ``profile.max_trial_s``.
    :param progress: a tqdm-like bar, reset to the total message count and advanced as read.
    :param recover: read damaged bags with the recovering readers (losses in the summary).
    :param batch: decode joint states and wrenches in runs (:mod:`ikt_ros.extract_batch`, the
        same dataset); False: message by message.
    :returns: the dataset (possibly without any block) and the summary.
    :raises BagError: a bag that cannot be read or lacks a required topic (checked for every bag
        before any is extracted); ``DataLossError`` (a ``BagError``) for a damaged bag unless
        ``recover``; ``SegmentationError`` for a bad trial table; ``DatasetError`` for
        a duplicate trial (``on_duplicate="error"``); ``ConfigError`` for bad arguments.
    """
    if on_duplicate not in ("error", "keep-first"):
        raise ConfigError(f"on_duplicate {on_duplicate!r}: expected 'error' or 'keep-first'")
    started = time.perf_counter()
    bag_paths = [Path(p) for p in paths]
    if not bag_paths:
        raise ConfigError("no bags given")
    wanted, explicit = resolve_topics(profile, topics)
    events = _events(trial_table, profile)
    with_table = events is not None
    summary = ExtractionSummary(robot=profile.name)
    plans = []
    for path in bag_paths:  # Check every bag before reading any: fail in seconds, not hours.
        with BagReader(path, recover=recover) as bag:
            plans.append(plan_bag(bag, wanted, explicit, with_table=with_table))
            summary.data_loss += [f"{path}: {loss}" for loss in bag.losses]
            summary.lost_messages += bag.lost_messages
    if progress is not None:
        progress.reset(total=sum(p.messages for p in plans))
    collector = _Collector(profile, summary, on_duplicate, with_table)
    for plan in plans:
        for note in plan.notes:
            summary.note(note)
        for topic, msgtype, n, why in plan.skipped:
            summary.failed_messages.add(f"{topic} ({msgtype})", why, n=n)
        bag_started = time.perf_counter()
        name = str(plan.path)
        if progress is not None:
            progress.set_description(plan.path.name)
        segmenter = Segmenter.from_profile(
            profile, max_trial_s=max_trial_s, reorder_window_s=reorder_window_s,
            on_outcome=_segmentation_hook(summary, name),
            time_jump_s=max(TIME_JUMP_S, 2 * reorder_window_s),
        )
        collector.absent = {m for k, m in MODALITY_OF.items() if k not in plan.topics}
        result = BagResult(path=name, format=plan.format, topics=dict(plan.topics))
        with BagReader(plan.path, recover=recover) as bag:
            # Batches reach the segmenter up to span_s out of order: keep that inside the window
            # (half of it: a 1 s window gives 0.5 s runs, 25 % less CPU than 0.2 s on a UR5 bag).
            batched = batch and reorder_window_s > 0
            stream = (BatchRecordStream if batched else RecordStream)(
                bag, plan, profile, summary, progress.update if progress is not None else None)
            if isinstance(stream, BatchRecordStream):
                stream.span_s = min(stream.span_s, reorder_window_s / 2)
            items: Iterable[StreamItem] = stream
            if events is not None:
                items = merge_by_stamp(events, stream)
            for trial in segment_stream(items, segmenter):
                result.trials += 1
                collector.add(trial, name)
            result.messages = stream.messages
        report = segmenter.report
        if report.time_jumps:
            summary.note(f"{name}: the stamps jumped back {report.time_jumps} time(s) (a looping "
                         "replay was recorded?): segmentation restarted at each jump; a trial "
                         "open at a jump is counted as reset")
        for kind in ("late_samples", "bad_samples", "outside_samples", "duplicate_samples",
                     "gap_trials"):
            counter = getattr(report, kind)
            summary.samples.update({f"{kind}.{m}": n for m, n in counter.items() if n})
        for warning in bag.warnings:
            summary.note(f"{name}: {warning}")
        result.seconds = round(time.perf_counter() - bag_started, 3)
        summary.bags.append(result)
    dataset = collector.finish()
    summary.elapsed_s = time.perf_counter() - started
    return dataset, summary
