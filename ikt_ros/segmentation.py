"""Behavior events -> trials: a streaming segmenter with bounded memory.

Use (live node, bag replay and offline extraction alike)::

    segmenter = Segmenter.from_profile(profile)   # or Segmenter(robot=..., n_joints=...)
    for record in records:     # JointSample | WrenchSample | AudioFrames | BehaviorEventRecord
        for trial in segmenter.push(record):        # io.convert output, in arrival order
            features = extract_features(trial, profile.features)
    for trial in segmenter.finish():              # end of stream (bag end, shutdown)
        ...
    segmenter.report.summary()                           # every outcome, counted

or, offline, ``for trial in segment_stream(merge_by_stamp(events, samples), segmenter)``.
A bag recorded without events gets its events from a trial table
(:func:`ikt_ros.trial_table.load_trial_events`).

Time. Everything is placed by its header stamp ``t_ns`` (sensor time), never by arrival time.
Records may arrive out of order by up to ``reorder_window_s``: :meth:`Segmenter.push` keeps them in
a small heap and hands them to the trial state machine in stamp order once the newest stamp seen
(the *watermark*) is more than the window ahead. So any arrival order in which no record is more
than the window older than a record that arrived before it gives exactly the same trials and
outcomes. A record older than that (stamp below the last stamp already processed) is dropped and
counted (``report.late_samples``, or a ``late_event`` outcome). At equal stamps events go before
samples (in arrival order among themselves), so a sample stamped exactly at START belongs to the
trial and one stamped exactly at END does not: a trial holds the samples with
``start_ns <= t_ns < end_ns``. A trial is therefore emitted by the first :meth:`~Segmenter.push`
whose stamp is more than ``reorder_window_s`` past its END (or by :meth:`~Segmenter.advance_to`,
or :meth:`~Segmenter.finish`).

Memory. Samples are buffered only while a trial is open (plus the reorder heap, which holds about
``reorder_window_s`` of records, and the last audio chunk(s), which may straddle the next START).
A trial open longer than ``max_trial_s`` is closed and discarded, so no buffer outgrows
``max_trial_s`` of data, and after a trial is emitted its buffers are released. Two hard caps
hold even for a flood of records: an open trial holding more than ``max_trial_mb`` of samples is
discarded (``oversized``), and the reorder heap holds at most ``max_pending`` records (beyond
that the oldest is processed at once; a record that then arrives behind it counts as late).

Outcomes. Every trial-level decision is an :class:`Outcome` (``report.counts``, the last
``log_size`` in ``report.recent``, and ``on_outcome`` if given):

===================== =====================================================================
``emitted``           END matching the open START: the trial is returned. Modalities without
                      samples are named in ``Trial.missing``, stretches without samples longer
                      than ``max_gap_s`` in ``Trial.gaps`` (audio gaps are zero filled so the
                      timeline stays aligned); both are also counted in the report.
``restarted``         a second START while a trial is open: the open trial is discarded (its
                      extent is unknown: the robot restarted the behavior), the new one begins.
``mismatched_end``    END whose behavior, object (label or ``object_id``) or trial index differs
                      from the open START: the labels contradict each other, so the trial is
                      discarded and closed.
``aborted``           ABORT while a trial is open: the trial is discarded.
``zero_length``       END at the START stamp: discarded.
``overlong``          no END within ``max_trial_s`` of START: closed and discarded (a never
                      ending stream therefore costs at most ``max_trial_s`` of buffer).
``oversized``         the open trial holds more than ``max_trial_mb`` of samples: discarded.
``unfinished``        the stream ended (:meth:`~Segmenter.finish`) with a trial open.
``reset``             :meth:`~Segmenter.reset` with a trial open, or a clock jump (below).
``end_without_start`` END (``abort_without_start``: ABORT) with no trial open: ignored.
``stale_end``         END/ABORT of the trial that was just discarded (e.g. after ``overlong``).
``foreign_robot``     an event naming another robot: ignored.
``late_event``        an event older than the reorder window allows: ignored.
===================== =====================================================================

Clock jumps. With ``time_jump_s`` set, a START stamped more than ``time_jump_s`` before the
newest stamp seen means the clock jumped back (a looping replay, a restarted simulator): the
segmenter first finishes what its reorder heap holds (trials that ended before the jump are
still emitted), discards an open trial as ``reset``, counts ``report.time_jumps`` and starts
afresh with that START. Without it (the default) such a START is a ``late_event``. Only a START
triggers this: a single sensor with a skewed clock must not tear down trials.

Audio. :class:`AudioFrames` are downmixed to mono (mean over channels) on arrival and kept as
chunks stamped with their first sample. A trial's audio is the chunks laid on one timeline by
sample counting (a chunk stamped more than ``max_gap_s`` later than the count expects starts a gap,
filled with zeros), anchored at the median of the chunks' stamp offsets (robust to per-chunk stamp
jitter), cut at the first sample at or after START and
before END: sample ``k`` is at ``audio_t_ns + k * 1e9 / audio_rate_hz``. Chunks at another rate
than the trial's first chunk are dropped (``report.bad_samples['audio']``).

Duplicates. A sample stamped exactly as the previous sample of its modality (a message recorded
or published twice) is used once; the repeats are counted (``report.duplicate_samples``).
"""

from __future__ import annotations

import bisect
import enum
import heapq
import math
from collections import Counter, deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from ikt_ros.config import RobotProfile
from ikt_ros.errors import ConfigError
from ikt_ros.records import (
    AudioFrames,
    AudioRun,
    BehaviorEventRecord,
    EventPhase,
    JointSample,
    SampleBlock,
    StreamGap,
    Trial,
    WrenchSample,
)

__all__ = [
    "Outcome",
    "OutcomeKind",
    "SegmentationReport",
    "Segmenter",
    "StreamItem",
    "flat_modalities",
    "merge_by_stamp",
    "segment_stream",
]

StreamItem = (JointSample | WrenchSample | AudioFrames | BehaviorEventRecord | SampleBlock
              | AudioRun)
"""What a :class:`Segmenter` consumes (a :class:`SampleBlock`: its samples, one by one; an
:class:`AudioRun`: its chunks, one by one)."""

_NS = 1_000_000_000


class OutcomeKind(str, enum.Enum):
    """What happened to a trial or a stray event (see the module docstring)."""

    EMITTED = "emitted"
    RESTARTED = "restarted"
    MISMATCHED_END = "mismatched_end"
    ABORTED = "aborted"
    ZERO_LENGTH = "zero_length"
    OVERLONG = "overlong"
    OVERSIZED = "oversized"
    UNFINISHED = "unfinished"
    RESET = "reset"
    END_WITHOUT_START = "end_without_start"
    ABORT_WITHOUT_START = "abort_without_start"
    STALE_END = "stale_end"
    FOREIGN_ROBOT = "foreign_robot"
    LATE_EVENT = "late_event"


@dataclass(frozen=True)
class Outcome:
    """One segmentation decision: ``kind``, when (``t_ns``), for which trial, and why."""

    kind: OutcomeKind
    t_ns: int
    robot: str
    behavior: str
    object_label: str
    trial: int
    start_ns: int | None
    reason: str
    missing: tuple[str, ...] = ()
    gaps: tuple[StreamGap, ...] = ()


@dataclass
class SegmentationReport:
    """Counts of everything the segmenter decided or dropped.

    ``counts``: outcomes by kind; ``recent``: the last outcomes (bounded); ``late_samples``,
    ``bad_samples``, ``outside_samples``: samples per modality dropped as too late, malformed
    (wrong shape or audio rate), or outside every trial; ``missing_modalities`` / ``gap_trials``:
    emitted trials lacking a modality / having a gap in it; ``time_jumps``: restarts after the
    clock jumped back.
    """

    log_size: int = 1000
    counts: Counter[OutcomeKind] = field(default_factory=Counter)
    recent: deque[Outcome] = field(init=False)
    late_samples: Counter[str] = field(default_factory=Counter)
    bad_samples: Counter[str] = field(default_factory=Counter)
    outside_samples: Counter[str] = field(default_factory=Counter)
    missing_modalities: Counter[str] = field(default_factory=Counter)
    gap_trials: Counter[str] = field(default_factory=Counter)
    duplicate_samples: Counter[str] = field(default_factory=Counter)
    time_jumps: int = 0

    def __post_init__(self) -> None:
        self.recent = deque(maxlen=self.log_size)

    def count(self, kind: OutcomeKind | str) -> int:
        """How many outcomes of ``kind`` there were."""
        return self.counts[OutcomeKind(kind)]

    def summary(self) -> dict[str, int]:
        """Flat, JSON-ready counts: ``<kind>`` and ``<counter>.<modality>`` keys, non-zero only."""
        out = {kind.value: n for kind, n in self.counts.items() if n}
        if self.time_jumps:
            out["time_jumps"] = self.time_jumps
        for name in ("late_samples", "bad_samples", "outside_samples", "duplicate_samples",
                     "missing_modalities", "gap_trials"):
            counter: Counter[str] = getattr(self, name)
            out.update({f"{name}.{key}": n for key, n in sorted(counter.items()) if n})
        return out


@dataclass
class _Chunk:
    """Mono audio samples ``(n,)`` float32 from ``t_ns`` at ``rate_hz``."""

    t_ns: int
    samples: npt.NDArray[np.float32]
    rate_hz: int

    @property
    def end_ns(self) -> int:
        return self.t_ns + (self.samples.size * _NS) // self.rate_hz


@dataclass
class _Open:
    """Buffers of the open trial."""

    start: BehaviorEventRecord
    effort_t: list[int] = field(default_factory=list)
    effort: list[npt.NDArray[np.float64]] = field(default_factory=list)
    force_t: list[int] = field(default_factory=list)
    force: list[npt.NDArray[np.float64]] = field(default_factory=list)
    audio: list[_Chunk] = field(default_factory=list)
    nbytes: int = 0
    blocks: dict[str, list[tuple[npt.NDArray[np.int64], npt.NDArray[np.float64]]]] = field(
        default_factory=lambda: {"effort": [], "force": []})
    """Samples added as blocks (:meth:`Segmenter.push`), after the single ones are sealed."""

    def size(self) -> int:
        rows = sum(len(t) for parts in self.blocks.values() for t, _ in parts)
        return len(self.effort) + len(self.force) + len(self.audio) + rows

    def seal(self, modality: str) -> None:
        """Move the single samples of ``modality`` into a block piece (keeps stamp order)."""
        stamps, rows = ((self.effort_t, self.effort) if modality == "effort"
                        else (self.force_t, self.force))
        if stamps:
            self.blocks[modality].append((np.asarray(stamps, dtype=np.int64), np.stack(rows)))
            stamps.clear()
            rows.clear()

    def series(self, modality: str, width: int) -> tuple[npt.NDArray[np.int64],
                                                        npt.NDArray[np.float64]]:
        """All samples of ``modality``: stamps ``(n,)`` and values ``(n, width)``."""
        self.seal(modality)
        parts = self.blocks[modality]
        if not parts:
            return np.empty(0, dtype=np.int64), np.empty((0, width), dtype=np.float64)
        return (np.concatenate([t for t, _ in parts]),
                np.concatenate([v for _, v in parts]).reshape(-1, width))


@dataclass
class _Pending:
    """A block's samples waiting in the reorder stage: stamps, values, arrival numbers."""

    stamps: npt.NDArray[np.int64]
    values: npt.NDArray[np.float64]
    seq0: int  # sample i arrived as record number seq0 + i
    times: list[int] = field(default_factory=list)  # stamps as ints (bisect beats numpy here)
    distinct: bool = False  # known: no two samples share a stamp (so no inner duplicates)

    def __post_init__(self) -> None:
        if not self.times:
            self.times = self.stamps.tolist()

    def before(self, key: tuple[int, int, int] | None) -> int:
        """How many leading samples sort before heap key ``(t, rank, seq)`` (all if None)."""
        if key is None:
            return len(self.times)
        t, rank, seq = key
        k = bisect.bisect_left(self.times, t)
        if rank == 1:  # samples at the same stamp that arrived earlier go first
            equal = bisect.bisect_right(self.times, t, lo=k)
            k += min(max(seq - (self.seq0 + k), 0), equal - k)
        return k

    def split(self, k: int) -> tuple[_Pending, _Pending]:
        """The first ``k`` samples and the rest."""
        return (_Pending(self.stamps[:k], self.values[:k], self.seq0, self.times[:k],
                         self.distinct),
                _Pending(self.stamps[k:], self.values[k:], self.seq0 + k, self.times[k:],
                         self.distinct))


_Identity = tuple[str | int, ...]
"""(behavior, object_label, trial index[, object_id when set]) of a trial's events."""


def _identity(event: BehaviorEventRecord) -> _Identity:
    if event.object_id:
        return (event.behavior, event.object_label, int(event.trial), event.object_id)
    return (event.behavior, event.object_label, int(event.trial))


_NO_VALUES = np.full(0, np.nan)
_NOT_RECORDS = (BehaviorEventRecord, SampleBlock, AudioRun)
"""What :meth:`Segmenter.push_all` hands to :meth:`Segmenter.push` one by one."""


def _single(modality: str, t_ns: int, row: npt.NDArray[np.float64]) -> JointSample | WrenchSample:
    """One sample of a block as the record the per-sample path takes."""
    if modality == "effort":
        return JointSample(t_ns=t_ns, position=_NO_VALUES, velocity=_NO_VALUES, effort=row)
    return WrenchSample(t_ns=t_ns, force=row, torque=_NO_VALUES)


def _modality(item: StreamItem) -> str:
    if isinstance(item, SampleBlock):
        return item.modality
    if isinstance(item, JointSample):
        return "effort"
    if isinstance(item, WrenchSample):
        return "force"
    if isinstance(item, AudioFrames | AudioRun):
        return "audio"
    return "events"


class Segmenter:
    """Cut time-stamped sensor records into trials at behavior START / END events.

    :param robot: robot name given to the trials; events naming another robot are ignored
        (an event with an empty robot name is accepted).
    :param n_joints: effort channels per :class:`JointSample` (the profile's joint count).
    :param max_trial_s: a trial open longer than this is discarded as ``overlong``.
    :param reorder_window_s: how far out of stamp order records may arrive (>= 0); also the
        latency between an END's stamp and the trial's emission.
    :param max_gap_s: stretches without samples longer than this are reported in ``Trial.gaps``.
    :param log_size: how many recent outcomes ``report.recent`` keeps.
    :param on_outcome: called with every :class:`Outcome` as it happens.
    :param time_jump_s: a START this far behind the newest stamp restarts the segmenter (a
        clock jump; ``None``: off). Must exceed ``reorder_window_s``.
    :param max_trial_mb: an open trial holding more samples than this (MB) is ``oversized``.
    :param max_pending: most records the reorder heap holds.
    """

    def __init__(
        self,
        *,
        robot: str,
        n_joints: int,
        max_trial_s: float = 60.0,
        reorder_window_s: float = 0.5,
        max_gap_s: float = 0.1,
        log_size: int = 1000,
        on_outcome: Callable[[Outcome], None] | None = None,
        time_jump_s: float | None = None,
        max_trial_mb: float = 256.0,
        max_pending: int = 100_000,
    ) -> None:
        if isinstance(n_joints, bool) or not isinstance(n_joints, int) or n_joints <= 0:
            raise ConfigError(f"segmenter: n_joints must be a positive integer, got {n_joints!r}")
        if not (max_trial_s > 0 and math.isfinite(max_trial_s)):
            raise ConfigError(f"segmenter: max_trial_s must be > 0, finite, got {max_trial_s!r}")
        if not (reorder_window_s >= 0 and math.isfinite(reorder_window_s)):
            raise ConfigError(
                f"segmenter: reorder_window_s must be >= 0 and finite, got {reorder_window_s!r}"
            )
        if not (max_gap_s > 0 and math.isfinite(max_gap_s)):
            raise ConfigError(f"segmenter: max_gap_s must be > 0 and finite, got {max_gap_s!r}")
        if log_size < 0:
            raise ConfigError(f"segmenter: log_size must be >= 0, got {log_size!r}")
        if time_jump_s is not None and not (math.isfinite(time_jump_s)
                                            and time_jump_s > reorder_window_s):
            raise ConfigError(f"segmenter: time_jump_s must be finite and > reorder_window_s "
                              f"({reorder_window_s!r}), got {time_jump_s!r}")
        self.robot = robot
        self.n_joints = n_joints
        self.max_trial_s = float(max_trial_s)
        self.reorder_window_s = float(reorder_window_s)
        self.max_gap_s = float(max_gap_s)
        self.on_outcome = on_outcome
        self.report = SegmentationReport(log_size=log_size)
        self._max_trial_ns = round(self.max_trial_s * _NS)
        self._window_ns = round(self.reorder_window_s * _NS)
        self._max_gap_ns = round(self.max_gap_s * _NS)
        self._jump_ns = round(time_jump_s * _NS) if time_jump_s is not None else None
        if not (max_trial_mb > 0 and math.isfinite(max_trial_mb)):
            raise ConfigError(f"segmenter: max_trial_mb must be > 0, got {max_trial_mb!r}")
        if isinstance(max_pending, bool) or not isinstance(max_pending, int) or max_pending < 1:
            raise ConfigError(f"segmenter: max_pending must be a positive integer, got "
                              f"{max_pending!r}")
        self.max_trial_mb = float(max_trial_mb)
        self.max_pending = max_pending
        self._max_bytes = round(self.max_trial_mb * 1e6)
        self._heap: list[tuple[int, int, int, StreamItem | _Chunk]] = []
        self._seq = 0
        self._watermark: int | None = None
        self._core_ns: int | None = None
        self._open: _Open | None = None
        self._discarded: _Identity | None = None
        self._last_stamp: dict[str, int] = {}
        self._audio_tail: deque[_Chunk] = deque()
        self._blocks: dict[str, deque[_Pending]] = {"effort": deque(), "force": deque()}
        self._block_rows = 0

    @classmethod
    def from_profile(
        cls,
        profile: RobotProfile,
        *,
        max_trial_s: float | None = None,
        reorder_window_s: float = 0.5,
        max_gap_s: float = 0.1,
        log_size: int = 1000,
        on_outcome: Callable[[Outcome], None] | None = None,
        time_jump_s: float | None = None,
    ) -> Segmenter:
        """A segmenter for ``profile``: its name, joint count and ``max_trial_s`` (unless set)."""
        return cls(
            robot=profile.name,
            n_joints=len(profile.joints),
            max_trial_s=profile.max_trial_s if max_trial_s is None else max_trial_s,
            reorder_window_s=reorder_window_s,
            max_gap_s=max_gap_s,
            log_size=log_size,
            on_outcome=on_outcome,
            time_jump_s=time_jump_s,
        )

    # -- state, for callers and tests ---------------------------------------------------------

    @property
    def is_open(self) -> bool:
        """Whether a trial is open (its START processed, no END yet)."""
        return self._open is not None

    @property
    def pending(self) -> int:
        """Records waiting in the reorder heap (samples of blocks included)."""
        return len(self._heap) + self._block_rows

    @property
    def buffered(self) -> int:
        """Samples and audio chunks held for the open trial (0 when none is open)."""
        return self._open.size() if self._open is not None else 0

    @property
    def audio_tail(self) -> int:
        """Audio chunks kept while idle because they may straddle the next START."""
        return len(self._audio_tail)

    # -- feeding --------------------------------------------------------------------------------

    def push(self, item: StreamItem) -> list[Trial]:
        """Feed one record (any order within the reorder window); returns the finished trials."""
        if isinstance(item, SampleBlock):
            return self._push_block(item)
        if isinstance(item, AudioRun):
            return self.push_all(list(item.frames))
        t = int(item.t_ns)
        done: list[Trial] = []
        if (self._jump_ns is not None and self._watermark is not None
                and isinstance(item, BehaviorEventRecord) and item.phase is EventPhase.START
                and t < self._watermark - self._jump_ns):
            done = self._time_jump(t)
        if self._core_ns is not None and t < self._core_ns:
            self._late(item, t)
            return done
        entry: StreamItem | _Chunk
        if isinstance(item, BehaviorEventRecord):
            entry, rank = item, 0
        else:
            checked = self._check_sample(item)
            if checked is None:
                return done
            entry, rank = checked, 1
        heapq.heappush(self._heap, (t, rank, self._seq, entry))
        self._seq += 1
        self._watermark = t if self._watermark is None else max(self._watermark, t)
        done += self._release(self._watermark - self._window_ns)
        while self.pending > self.max_pending:  # a flood: process the oldest now
            self._process_oldest(done)
        return done

    def push_all(self, items: list[StreamItem]) -> list[Trial]:
        """Feed several records at once: the same trials and outcomes as :meth:`push` on each.

        Sensor records (no events, no blocks) in stamp order that none of the releases between
        them could make late are put in the reorder stage together and released once (one
        release instead of one per record: each record then costs a heap insertion); any other
        list is pushed record by record.
        """
        stamps = [int(item.t_ns) for item in items]
        if not stamps:
            return []
        first = stamps[0]
        window = self._window_ns
        if (any(isinstance(item, _NOT_RECORDS) for item in items)
                or stamps != sorted(stamps)
                or (self._core_ns is not None and first < self._core_ns)
                or (self._watermark is not None and first < self._watermark - window)
                or self.pending + len(items) > self.max_pending):
            done: list[Trial] = []
            for item in items:
                done += self.push(item)
            return done
        # Each release between two of these records would process only records stamped below
        # (the newest stamp so far - window) <= the next record's stamp: none of them is late,
        # every record is processed in the same (stamp, rank, arrival) order, and an overlong
        # trial is closed by the first record past max_trial_s either way.
        heap = self._heap
        for t, item in zip(stamps, items, strict=True):
            checked = self._check_sample(item)
            if checked is None:
                continue
            heapq.heappush(heap, (t, 1, self._seq, checked))
            self._seq += 1
            self._watermark = t if self._watermark is None else max(self._watermark, t)
        if self._watermark is None:
            return []
        return self._release(self._watermark - window)

    def _may_defer(self, item: StreamItem | _Chunk) -> bool:
        """Whether block samples sorted before ``item`` may be processed after it, same result.

        True for an audio chunk that can neither close the open trial (``overlong``,
        ``oversized``) nor meet it in another order: audio and sample buffers are separate.
        """
        if not isinstance(item, _Chunk):
            return False
        opened = self._open
        if opened is None:
            return True
        pending_bytes = self._block_rows * 8 * (self.n_joints + 1)
        return (item.t_ns - opened.start.t_ns <= self._max_trial_ns
                and opened.nbytes + item.samples.nbytes + 64 + pending_bytes <= self._max_bytes)

    def _process_oldest(self, done: list[Trial]) -> None:
        """Process the oldest pending record, in the heap or in a block."""
        heads = [(q[0].times[0], 1, q[0].seq0) for q in self._blocks.values() if q]
        oldest = min(heads) if heads else None
        if oldest is not None and (not self._heap or oldest < self._heap[0][:3]):
            self._flush_blocks((oldest[0], 1, oldest[2] + 1), done)
            return
        t_old, _, _, item = heapq.heappop(self._heap)
        self._process(t_old, item, done)

    def advance_to(self, now_ns: int) -> list[Trial]:
        """Declare that no record older than ``now_ns - reorder_window`` will come (a timer tick).

        Releases what the reorder heap holds up to there and closes an ``overlong`` trial even when
        no record arrives.
        """
        now = int(now_ns)
        self._watermark = now if self._watermark is None else max(self._watermark, now)
        return self._release(self._watermark - self._window_ns)

    def finish(self) -> list[Trial]:
        """End of stream: process everything still pending, discard an open trial (``unfinished``).

        The segmenter is then empty and can take a new stream.
        """
        trials = self._release(None)
        if self._open is not None:
            self._discard(OutcomeKind.UNFINISHED, self._core_ns or 0,
                          "the stream ended before END")
        self._clear()
        return trials

    def reset(self) -> None:
        """Forget everything (e.g. after a clock jump); an open trial is counted as ``reset``."""
        if self._open is not None:
            self._discard(OutcomeKind.RESET, self._core_ns or 0, "segmenter reset")
        self._clear()

    # -- internals ------------------------------------------------------------------------------

    def _clear(self) -> None:
        for queue in self._blocks.values():
            queue.clear()
        self._block_rows = 0
        self._heap.clear()
        self._watermark = None
        self._core_ns = None
        self._open = None
        self._discarded = None
        self._audio_tail.clear()

    def _time_jump(self, t: int) -> list[Trial]:
        """The clock jumped back to ``t``: finish the past, discard an open trial, restart."""
        assert self._watermark is not None
        back_s = (self._watermark - t) / _NS
        trials = self._release(None)
        if self._open is not None:
            self._discard(OutcomeKind.RESET, self._core_ns or t,
                          f"the clock jumped back {back_s:.3f} s (a looping replay?)")
        self._clear()
        self.report.time_jumps += 1
        return trials

    def _late(self, item: StreamItem, t: int) -> None:
        if isinstance(item, BehaviorEventRecord):
            reason = (f"{item.phase.name} stamped {t} arrived after records up to {self._core_ns} "
                      "were processed (older than the reorder window)")
            self._outcome(OutcomeKind.LATE_EVENT, t, item, None, reason)
        else:
            self.report.late_samples[_modality(item)] += 1

    # -- blocks: the same decisions as pushing their samples one by one ---------------------------

    def _push_block(self, block: SampleBlock) -> list[Trial]:
        stamps = np.asarray(block.stamps, dtype=np.int64)
        values = np.asarray(block.values, dtype=np.float64)
        modality = block.modality
        width = self.n_joints if modality == "effort" else 3
        n = int(stamps.size)
        if modality not in self._blocks or values.shape != (n, width):
            self.report.bad_samples[modality] += n
            return []
        if n == 0:
            return []
        queue = self._blocks[modality]
        times = stamps.tolist()
        if (times != sorted(times) or (queue and times[0] < queue[-1].times[-1])
                or self.pending + n > self.max_pending):
            return self._push_singly(modality, stamps, values)  # exact, per sample
        if self._core_ns is not None and times[0] < self._core_ns:
            late = bisect.bisect_left(times, self._core_ns)
            self.report.late_samples[modality] += late
            stamps, values, times = stamps[late:], values[late:], times[late:]
            n -= late
            if n == 0:
                return []
        queue.append(_Pending(stamps, values, self._seq, times, len(set(times)) == n))
        self._seq += n
        self._block_rows += n
        newest = times[-1]
        self._watermark = newest if self._watermark is None else max(self._watermark, newest)
        return self._release(self._watermark - self._window_ns)

    def _push_singly(self, modality: str, stamps: npt.NDArray[np.int64],
                     values: npt.NDArray[np.float64]) -> list[Trial]:
        done: list[Trial] = []
        for t, row in zip(stamps.tolist(), values, strict=True):
            done += self.push(_single(modality, t, row))
        return done

    def _take(self, modality: str, key: tuple[int, int, int] | None) -> list[_Pending]:
        """Remove and return the pending samples of ``modality`` that sort before ``key``."""
        queue = self._blocks[modality]
        taken: list[_Pending] = []
        while queue:
            head = queue[0]
            k = head.before(key)
            if k == 0:
                break
            if k == head.stamps.size:
                taken.append(queue.popleft())
                continue
            first, queue[0] = head.split(k)
            taken.append(first)
            break
        self._block_rows -= sum(len(p.times) for p in taken)
        return taken

    def _flush_blocks(self, key: tuple[int, int, int] | None, trials: list[Trial]) -> None:
        """Process the block samples that sort before heap key ``key`` (None: all of them)."""
        if key is not None and all(not q or q[0].times[0] > key[0]
                                   for q in self._blocks.values()):
            return  # the common case between two heap records: nothing to do
        taken = {m: self._take(m, key) for m in self._blocks}
        parts = [(m, p) for m, ps in taken.items() for p in ps]
        if not parts:
            return
        last = max(p.times[-1] for _, p in parts)
        # A sample stamped as the previous one of its modality is a duplicate (see _process):
        # count them now, but change no state before the cap check may hand over to singles.
        unique, dups, newest = self._without_duplicates(parts)
        opened = self._open
        if opened is None:
            for m, p in unique:
                self.report.outside_samples[m] += len(p.times)
            self._commit_duplicates(dups, newest)
            self._core_ns = max(last, self._core_ns or last)  # a deferred chunk may be newer
            return
        cut = opened.start.t_ns + self._max_trial_ns
        inside = [(m, p, bisect.bisect_right(p.times, cut)) for m, p in unique]
        added = sum(k * (8 * (self.n_joints + 1) if m == "effort" else 32) for m, _, k in inside)
        if opened.nbytes + added > self._max_bytes:  # the cap falls inside: decide per sample
            self._process_singly(parts, trials)
            return
        self._commit_duplicates(dups, newest)
        first_after: int | None = None
        for m, p, k in inside:
            if k:
                opened.seal(m)
                opened.blocks[m].append((p.stamps[:k], p.values[:k]))
            if k < len(p.times):
                first_after = p.times[k] if first_after is None else min(first_after, p.times[k])
        opened.nbytes += added
        if first_after is not None:  # as _process: the first sample past max_trial_s closes it
            self._core_ns = first_after
            self._check_overlong(first_after)
            for m, p, k in inside:
                self.report.outside_samples[m] += len(p.times) - k
        self._core_ns = max(last, self._core_ns or last)

    def _without_duplicates(self, parts: list[tuple[str, _Pending]]
                            ) -> tuple[list[tuple[str, _Pending]], Counter[str], dict[str, int]]:
        """``parts`` less the samples stamped as the previous sample of their modality; the
        duplicates per modality; the last stamp per modality (``_last_stamp`` is not changed)."""
        unique: list[tuple[str, _Pending]] = []
        dups: Counter[str] = Counter()
        newest: dict[str, int] = {}
        for m, p in parts:
            prev = newest.get(m, self._last_stamp.get(m))
            times, stamps = p.times, p.stamps
            newest[m] = times[-1]
            if times[0] != prev and (p.distinct or not np.any(stamps[1:] == stamps[:-1])):
                unique.append((m, p))
                continue
            dup = np.empty(stamps.size, dtype=bool)
            dup[0] = times[0] == prev
            np.equal(stamps[1:], stamps[:-1], out=dup[1:])
            keep = ~dup
            dups[m] += int(dup.sum())
            if keep.any():
                unique.append((m, _Pending(stamps[keep], p.values[keep], p.seq0)))
        return unique, dups, newest

    def _commit_duplicates(self, dups: Counter[str], newest: dict[str, int]) -> None:
        if dups:
            self.report.duplicate_samples.update(dups)
        self._last_stamp.update(newest)

    def _process_singly(self, parts: list[tuple[str, _Pending]], trials: list[Trial]) -> None:
        rows = sorted((t, p.seq0 + i, m, p.values[i]) for m, p in parts
                      for i, t in enumerate(p.times))
        for t, _, m, row in rows:  # (stamp, arrival) keys are unique: rows never compare
            self._process(t, _single(m, t, row), trials)

    def _check_sample(self, item: StreamItem) -> StreamItem | _Chunk | None:
        """Validate a sample's shape; audio becomes a mono :class:`_Chunk`. ``None``: dropped."""
        if isinstance(item, AudioFrames):
            samples = np.asarray(item.samples)
            ok = samples.ndim in (1, 2) and item.rate_hz > 0 and samples.size > 0
            if ok:  # one channel: the mean over it is the channel itself
                mono = (samples if samples.ndim == 1 else samples[:, 0]
                        if samples.shape[1] == 1 else samples.mean(axis=1))
                return _Chunk(int(item.t_ns), np.asarray(mono, dtype=np.float32),
                              int(item.rate_hz))
        elif isinstance(item, JointSample):
            ok = np.shape(item.effort) == (self.n_joints,)
        elif isinstance(item, WrenchSample):
            ok = np.shape(item.force) == (3,)
        else:
            ok = False
        if not ok:
            self.report.bad_samples[_modality(item)] += 1
            return None
        return item

    def _release(self, limit: int | None) -> list[Trial]:
        """Process heap records stamped before ``limit`` (all if ``None``), in stamp order."""
        trials: list[Trial] = []
        heap = self._heap
        # Strictly before the limit, so that a record arriving up to the window late is never
        # behind one released at its own stamp; with no window, up to and including it.
        if limit is not None and self._window_ns == 0:
            limit += 1
        while heap and (limit is None or heap[0][0] < limit):
            if self._block_rows and not self._may_defer(heap[0][3]):
                self._flush_blocks(heap[0][:3], trials)  # block samples sorted before it
            t, _, _, item = heapq.heappop(heap)
            self._process(t, item, trials)
        if self._block_rows:
            self._flush_blocks(None if limit is None else (limit, 0, 0), trials)
        if limit is not None:
            self._check_overlong(limit)
        return trials

    def _check_overlong(self, now: int) -> None:
        if self._open is not None and now - self._open.start.t_ns > self._max_trial_ns:
            start = self._open.start.t_ns
            self._discard(OutcomeKind.OVERLONG, start + self._max_trial_ns,
                          f"no END within max_trial_s={self.max_trial_s:g} s of START")

    def _process(self, t: int, item: StreamItem | _Chunk, trials: list[Trial]) -> None:
        self._core_ns = t
        self._check_overlong(t)
        if isinstance(item, BehaviorEventRecord):
            trial = self._on_event(t, item)
            if trial is not None:
                trials.append(trial)
            return
        # Records come out of the heap in stamp order, so a sample stamped exactly as the
        # previous one of its modality is a duplicate (a message recorded twice): used once.
        modality = "audio" if isinstance(item, _Chunk) else _modality(item)
        if self._last_stamp.get(modality) == t:
            self.report.duplicate_samples[modality] += 1
            return
        self._last_stamp[modality] = t
        opened = self._open
        if isinstance(item, _Chunk):
            if opened is None:
                self.report.outside_samples["audio"] += 1
                tail = self._audio_tail
                while tail and tail[0].end_ns <= t:
                    tail.popleft()
                tail.append(item)
            else:
                opened.audio.append(item)
                opened.nbytes += item.samples.nbytes + 64
        elif opened is None:
            self.report.outside_samples[_modality(item)] += 1
        elif isinstance(item, JointSample):
            opened.effort_t.append(t)
            opened.effort.append(np.asarray(item.effort, dtype=np.float64))
            opened.nbytes += 8 * (self.n_joints + 1)
        elif isinstance(item, WrenchSample):
            opened.force_t.append(t)
            opened.force.append(np.asarray(item.force, dtype=np.float64))
            opened.nbytes += 32
        if opened is not None and opened.nbytes > self._max_bytes:
            self._discard(OutcomeKind.OVERSIZED, t,
                          f"more than max_trial_mb={self.max_trial_mb:g} MB of samples")

    def _on_event(self, t: int, event: BehaviorEventRecord) -> Trial | None:
        if event.robot and self.robot and event.robot != self.robot:
            self._outcome(OutcomeKind.FOREIGN_ROBOT, t, event, None,
                          f"event of robot {event.robot!r}, this segmenter is for {self.robot!r}")
            return None
        opened = self._open
        phase = EventPhase(event.phase)
        if phase is EventPhase.START:
            if opened is not None:
                self._discard(OutcomeKind.RESTARTED, t,
                              f"START of {_identity(event)} at {t} before END")
            self._start(t, event)
            return None
        if opened is None:
            if self._discarded == _identity(event):
                kind, reason = OutcomeKind.STALE_END, "its trial was already discarded"
            elif phase is EventPhase.END:
                kind, reason = OutcomeKind.END_WITHOUT_START, "no trial open"
            else:
                kind, reason = OutcomeKind.ABORT_WITHOUT_START, "no trial open"
            self._outcome(kind, t, event, None, reason)
            return None
        if phase is EventPhase.ABORT:
            self._discard(OutcomeKind.ABORTED, t, f"ABORT {_identity(event)} at {t}")
            return None
        if _identity(event) != _identity(opened.start):
            self._discard(OutcomeKind.MISMATCHED_END, t,
                          f"END {_identity(event)} does not match START {_identity(opened.start)}")
            return None
        if t <= opened.start.t_ns:
            self._discard(OutcomeKind.ZERO_LENGTH, t, "END at the START stamp")
            return None
        return self._emit(t)

    def _start(self, t: int, event: BehaviorEventRecord) -> None:
        opened = _Open(start=event)
        tail = self._audio_tail
        while tail:
            chunk = tail.popleft()
            if chunk.end_ns > t:
                opened.audio.append(chunk)
        self._open = opened
        self._discarded = None

    def _close(self, t: int) -> None:
        """Drop the open trial's buffers, keeping audio that may reach into the next trial."""
        if self._open is not None:
            self._audio_tail.extend(c for c in self._open.audio if c.end_ns > t)
        self._open = None

    def _discard(self, kind: OutcomeKind, t: int, reason: str) -> None:
        assert self._open is not None
        start = self._open.start
        self._outcome(kind, t, start, start.t_ns, reason)
        self._discarded = _identity(start)
        self._close(t)

    def _outcome(
        self,
        kind: OutcomeKind,
        t: int,
        event: BehaviorEventRecord,
        start_ns: int | None,
        reason: str,
        trial: Trial | None = None,
    ) -> None:
        outcome = Outcome(
            kind=kind, t_ns=t, robot=event.robot or self.robot, behavior=event.behavior,
            object_label=event.object_label, trial=int(event.trial), start_ns=start_ns,
            reason=reason,
            missing=trial.missing if trial is not None else (),
            gaps=trial.gaps if trial is not None else (),
        )
        self.report.counts[kind] += 1
        self.report.recent.append(outcome)
        if self.on_outcome is not None:
            self.on_outcome(outcome)

    def _emit(self, end: int) -> Trial:
        opened = self._open
        assert opened is not None
        start = opened.start.t_ns
        effort_t, effort = opened.series("effort", self.n_joints)
        force_t, force = opened.series("force", 3)
        audio, rate, audio_t, audio_gaps = self._cut_audio(opened.audio, start, end)
        gaps = (*self._gaps("effort", effort_t, start, end),
                *self._gaps("force", force_t, start, end), *audio_gaps)
        sizes = {"audio": audio.size, "effort": len(effort_t), "force": len(force_t)}
        missing = tuple(m for m in ("audio", "effort", "force") if sizes[m] == 0)
        trial = Trial(
            robot=self.robot or opened.start.robot, behavior=opened.start.behavior,
            object_label=opened.start.object_label, trial=int(opened.start.trial),
            start_ns=start, end_ns=end, effort_t_ns=effort_t, effort=effort, force_t_ns=force_t,
            force=force, audio=audio, audio_rate_hz=rate, audio_t_ns=audio_t, missing=missing,
            gaps=gaps, object_id=opened.start.object_id,
        )
        self.report.missing_modalities.update(missing)
        self.report.gap_trials.update({g.modality for g in gaps})
        notes = [f"missing {', '.join(missing)}"] if missing else []
        notes += [f"{g.modality} gap {g.duration_s:.3f} s" for g in gaps]
        self._outcome(OutcomeKind.EMITTED, end, opened.start, start, "; ".join(notes), trial)
        self._close(end)
        return trial

    def _gaps(
        self, modality: str, stamps: npt.NDArray[np.int64], start: int, end: int
    ) -> tuple[StreamGap, ...]:
        if stamps.size == 0:
            return ()
        points = np.concatenate(([start], stamps, [end]))
        where = np.flatnonzero(np.diff(points) > self._max_gap_ns)
        return tuple(StreamGap(modality, int(points[i]), int(points[i + 1])) for i in where)

    def _cut_audio(
        self, chunks: list[_Chunk], start: int, end: int
    ) -> tuple[npt.NDArray[np.float32], int, int, tuple[StreamGap, ...]]:
        """Lay the chunks on one timeline and cut ``[start, end)``: (audio, rate, t0, gaps)."""
        if not chunks:
            return np.empty(0, dtype=np.float32), 0, start, ()
        rate = chunks[0].rate_hz
        t0 = chunks[0].t_ns
        pieces: list[npt.NDArray[np.float32]] = []
        holes: list[tuple[int, int]] = []  # (first sample index, end sample index) zero filled
        offsets: list[int] = []  # chunk stamp minus the stamp its sample count predicts
        pos = 0
        for chunk in chunks:
            if chunk.rate_hz != rate:
                self.report.bad_samples["audio"] += 1
                continue
            expected = t0 + (pos * _NS) // rate
            if chunk.t_ns - expected > self._max_gap_ns:
                fill = ((chunk.t_ns - expected) * rate) // _NS
                pieces.append(np.zeros(fill, dtype=np.float32))
                holes.append((pos, pos + fill))
                pos += fill
                expected = t0 + (pos * _NS) // rate
            offsets.append(chunk.t_ns - expected)
            pieces.append(chunk.samples)
            pos += chunk.samples.size
        # Anchor the timeline on the median offset: robust to the jitter of single chunk stamps.
        t0 += int(np.median(offsets))
        # Sample k is at t0 + k / rate: keep start <= t_k < end (ceil of the fractional index).
        first = min(max(-((t0 - start) * rate // _NS), 0), pos)
        stop = min(max(-((t0 - end) * rate // _NS), first), pos)
        audio = np.concatenate(pieces)[first:stop]

        def stamp(k: int) -> int:
            return t0 + (k * _NS + rate // 2) // rate

        if audio.size == 0:
            return np.empty(0, dtype=np.float32), rate, start, ()
        lead = (start, stamp(first))
        trail = (stamp(stop), end)
        spans = [lead] + [(stamp(max(a, first)), stamp(min(b, stop))) for a, b in holes
                          if b > first and a < stop] + [trail]
        gaps = [StreamGap("audio", a, b) for a, b in spans if b - a > self._max_gap_ns]
        gaps.sort(key=lambda g: g.start_ns)
        return np.ascontiguousarray(audio), rate, stamp(first), tuple(gaps)


def merge_by_stamp(*streams: Iterable[StreamItem]) -> Iterator[StreamItem]:
    """Merge streams that are each in stamp order into one stamp-ordered stream.

    Ties go to the earlier argument, so pass the events first: then a sample stamped at a START
    reaches the segmenter after it even with ``reorder_window_s=0``.
    """
    return heapq.merge(*streams, key=lambda item: int(item.t_ns))


def segment_stream(items: Iterable[StreamItem], segmenter: Segmenter) -> Iterator[Trial]:
    """Offline use: push every record, then :meth:`Segmenter.finish`; yields the trials in order.

    Outcomes are in ``segmenter.report`` once the iterator is exhausted.
    """
    for item in items:
        yield from segmenter.push(item)
    yield from segmenter.finish()


def flat_modalities(trial: Trial) -> tuple[str, ...]:
    """Modalities of ``trial`` whose every channel is constant (a flat-lined or dead sensor).

    Features are still computed from them (a constant signal is data), but callers count them:
    an all-zero force sensor usually means a disconnected one. Needs two samples at least.
    """
    out = []
    for modality, values in (("audio", trial.audio), ("effort", trial.effort),
                             ("force", trial.force)):
        data = np.asarray(values)
        if data.dtype.kind != "f":  # float32 audio is compared as it is (no float64 copy):
            data = data.astype(np.float64)  # equal after the exact widening iff equal before
        if data.shape[0] < 2:
            continue
        finite = data[np.isfinite(data).all(axis=-1)] if data.ndim == 2 else data[
            np.isfinite(data)]
        if finite.shape[0] >= 2 and np.all(np.ptp(finite, axis=0) == 0):
            out.append(modality)
    return tuple(out)
