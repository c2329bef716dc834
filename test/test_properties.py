"""Property-based tests (hypothesis): converters, segmentation, trial tables, features, recovery.

Bounded for CI: every test sets ``max_examples`` and uses derandomized example generation, so a
run is reproducible and takes a few seconds. Other property tests live next to their modules
(PCM decoding: test_io_audio.py; arrival order: test_segmentation.py; feature shapes:
test_features_*.py; augmentation: test_augment.py).
"""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ikt_ros.catalogue import catalogue
from ikt_ros.errors import MessageError, SegmentationError
from ikt_ros.features.audio import audio_features
from ikt_ros.features.haptic import haptic_features
from ikt_ros.io import convert
from ikt_ros.io.recovery import ChunkRef, merge_chunks
from ikt_ros.records import (
    BEHAVIORS,
    BehaviorEventRecord,
    EventPhase,
    JointSample,
    Trial,
    WrenchSample,
    label_problem,
)
from ikt_ros.segmentation import OutcomeKind, Segmenter
from ikt_ros.trial_table import parse_trial_table, trial_table_events

BOUNDED = settings(max_examples=60, deadline=None, derandomize=True,
                   suppress_health_check=[HealthCheck.too_slow])
NS = 1_000_000_000
PROFILE = ("j0", "j1", "j2", "j3")
finite = st.floats(allow_nan=False, allow_infinity=False, width=64, min_value=-1e12,
                   max_value=1e12)


# -- converters -----------------------------------------------------------------------------------


@BOUNDED
@given(order=st.permutations((*PROFILE, "gripper", "head")), keep=st.integers(1, 6),
       values=st.lists(finite, min_size=6, max_size=6), t_ns=st.integers(0, 2**62))
def test_joint_states_map_by_name_whatever_the_order(order: list[str], keep: int,
                                                     values: list[float], t_ns: int) -> None:
    names = order[:keep]
    effort = np.array(values[:keep])
    msg = convert.joint_state_msg(JointSample(t_ns, np.zeros(keep), np.zeros(keep), effort),
                                  names)
    sample = convert.JointStateConverter(PROFILE, max_abs=np.inf)(msg)  # mapping, not bounds
    if not set(names) & set(PROFILE):
        assert sample is None  # another publisher's joints only
        return
    assert sample is not None and sample.t_ns == t_ns
    for j, joint in enumerate(PROFILE):
        if joint in names:
            assert sample.effort[j] == effort[names.index(joint)]
        else:
            assert math.isnan(sample.effort[j])


@BOUNDED
@given(force=st.lists(st.floats(width=64), min_size=3, max_size=3),
       t_ns=st.integers(0, 2**63 - 1))
def test_wrench_round_trip_keeps_finite_values_and_makes_the_rest_nan(force: list[float],
                                                                       t_ns: int) -> None:
    sample = convert.wrench_to_sample(convert.wrench_msg(
        WrenchSample(t_ns, np.array(force), np.zeros(3))))
    assert sample.t_ns == t_ns
    for sent, got in zip(force, sample.force, strict=True):
        assert got == sent if math.isfinite(sent) else math.isnan(got)


@BOUNDED
@given(t_ns=st.integers(0, 2**63 - 1))
def test_stamps_round_trip_exactly(t_ns: int) -> None:
    assert convert.stamp_to_ns(convert.time_msg(t_ns)) == t_ns
    assert convert.header_ns(convert.wrench_msg(WrenchSample(t_ns, np.zeros(3),
                                                             np.zeros(3)))) == t_ns


@BOUNDED
@given(t_ns=st.integers(0, 2**63 - 1),
       behavior=st.one_of(st.sampled_from(BEHAVIORS), st.text(min_size=1, max_size=12)),
       label=st.one_of(st.sampled_from(catalogue()), st.text(max_size=20)),
       trial=st.integers(0, 2**31 - 1),
       phase=st.sampled_from(list(EventPhase)), bad_phase=st.integers(3, 255))
def test_behavior_events_round_trip_and_bad_phases_are_refused(
        t_ns: int, behavior: str, label: str, trial: int, phase: EventPhase,
        bad_phase: int) -> None:
    record = BehaviorEventRecord(t_ns=t_ns, robot="ur5", behavior=behavior, object_label=label,
                                 trial=trial, phase=phase)
    msg = convert.behavior_event_msg(record)
    if label_problem(behavior, label) is not None:  # the one rule of issue 13, class 12
        try:
            convert.behavior_event_to_record(msg)
        except MessageError as err:
            assert "behavior" in str(err) or "object label" in str(err)
        else:  # pragma: no cover - a refusal is the property
            raise AssertionError(f"{behavior!r} / {label!r} accepted")
        return
    assert convert.behavior_event_to_record(msg) == record
    msg.phase = bad_phase
    try:
        convert.behavior_event_to_record(msg)
    except MessageError as err:
        assert "phase" in str(err)
    else:  # pragma: no cover - a refusal is the property
        raise AssertionError(f"phase {bad_phase} accepted")


# -- segmentation ---------------------------------------------------------------------------------

_events = st.lists(
    st.tuples(st.integers(0, 40), st.sampled_from(list(EventPhase)), st.integers(0, 2)),
    max_size=25)


@BOUNDED
@given(script=_events, jitter=st.lists(st.integers(0, 30), min_size=200, max_size=200),
       window_ms=st.sampled_from([0, 50, 300]), jump=st.booleans())
def test_segmenter_accounts_for_every_start_and_cuts_exactly(
        script: list[tuple[int, EventPhase, int]], jitter: list[int], window_ms: int,
        jump: bool) -> None:
    """Any event sequence, samples in any order within the window: never raises, every
    processed START ends in exactly one outcome, and a trial holds only its own samples."""
    ms = 1_000_000
    events = [BehaviorEventRecord(t_ns=NS + k * 100 * ms, robot="ur5", behavior="shake",
                                  object_label="x", trial=trial, phase=phase)
              for k, phase, trial in script]
    samples = [JointSample(t_ns=NS + k * 20 * ms, position=np.zeros(2), velocity=np.zeros(2),
                           effort=np.full(2, float(k))) for k in range(200)]
    items = sorted(events + samples, key=lambda i: i.t_ns)
    # arrival order: each record delayed by up to the window
    delay = [min(j, window_ms) * ms for j in jitter] * (len(items) // 200 + 1)
    arrival = sorted(range(len(items)), key=lambda i: items[i].t_ns + delay[i])
    seg = Segmenter(robot="ur5", n_joints=2, reorder_window_s=window_ms / 1000,
                    max_trial_s=2.0, time_jump_s=1.0 if jump else None)
    trials: list[Trial] = []
    for i in arrival:
        trials += seg.push(items[i])
    trials += seg.finish()
    counts = seg.report.counts
    closing = (OutcomeKind.EMITTED, OutcomeKind.RESTARTED, OutcomeKind.MISMATCHED_END,
               OutcomeKind.ABORTED, OutcomeKind.ZERO_LENGTH, OutcomeKind.OVERLONG,
               OutcomeKind.UNFINISHED, OutcomeKind.RESET, OutcomeKind.OVERSIZED)
    late_starts = sum(1 for o in seg.report.recent
                      if o.kind is OutcomeKind.LATE_EVENT and "START" in o.reason)
    starts = sum(e.phase is EventPhase.START for e in events)
    assert sum(counts[k] for k in closing) == starts - late_starts
    assert counts[OutcomeKind.EMITTED] == len(trials)
    for trial in trials:
        assert trial.start_ns < trial.end_ns
        assert np.all((trial.effort_t_ns >= trial.start_ns) & (trial.effort_t_ns < trial.end_ns))
        expected = [s.t_ns for s in samples if trial.start_ns <= s.t_ns < trial.end_ns]
        if not seg.report.late_samples:
            assert trial.effort_t_ns.tolist() == expected


# -- trial tables ---------------------------------------------------------------------------------


@BOUNDED
@given(durations=st.lists(st.tuples(st.integers(1, 10**10), st.integers(0, 10**10)),
                          min_size=1, max_size=8),
       labels=st.lists(st.sampled_from(["", "red-rice-50g", "blue-pasta-100g"]), min_size=8,
                       max_size=8))
def test_trial_table_text_round_trips_to_alternating_events(
        durations: list[tuple[int, int]], labels: list[str]) -> None:
    lines = ["start_s,end_s,behavior,object,trial"]
    t = 1_700_000_000 * NS
    spans = []
    for i, (length, pause) in enumerate(durations):
        start, end = t + pause, t + pause + length
        spans.append((start, end))
        lines.append(f"{start // NS}.{start % NS:09d},{end // NS}.{end % NS:09d},shake,"
                     f"{labels[i]},{i}")
        t = end
    rows = parse_trial_table(lines)
    assert [(r.start_ns, r.end_ns) for r in rows] == spans
    events = trial_table_events(rows, robot="ur5")
    assert [e.phase for e in events] == [EventPhase.START, EventPhase.END] * len(rows)
    assert [e.t_ns for e in events] == sorted(e.t_ns for e in events)


@BOUNDED
@given(cell=st.text(max_size=30))
def test_trial_table_cells_parse_or_name_the_line(cell: str) -> None:
    text = ["start_s,end_s,behavior,object,trial", f"1.0,{cell},shake,x,0"]
    try:
        rows = parse_trial_table(text, source="t.csv")
    except SegmentationError as err:
        assert str(err).startswith("t.csv")
    else:
        assert rows[0].end_ns > rows[0].start_ns


# -- features -------------------------------------------------------------------------------------


@BOUNDED
@given(level=finite, n=st.integers(2, 300), channels=st.integers(1, 7),
       bins=st.integers(1, 12))
def test_flat_lined_haptic_signal_gives_its_level_in_every_bin(
        level: float, n: int, channels: int, bins: int) -> None:
    t = np.linspace(0, NS - 1, n).astype(np.int64)
    out = haptic_features(np.full((n, channels), level), t, start_ns=0, end_ns=NS,
                          n_time_bins=bins)
    assert out.shape == (bins * channels,)
    np.testing.assert_allclose(out, level, rtol=1e-12, atol=0)


@settings(max_examples=15, deadline=None, derandomize=True)
@given(level=st.floats(-1, 1), seconds=st.floats(0.05, 2.0))
def test_silent_or_constant_audio_gives_finite_features(level: float, seconds: float) -> None:
    y = np.full(int(16000 * seconds), level, dtype=np.float32)
    out = audio_features(y, sr=16000, n_fft=1024, hop_length=512, n_mels=60,
                         n_time_bins=10, n_freq_bins=10)
    assert out.shape == (100,) and np.all(np.isfinite(out))


# -- recovery: the lazy merge of chunks -------------------------------------------------------


@BOUNDED
@given(chunks=st.lists(st.lists(st.integers(0, 1000), min_size=1, max_size=30), max_size=12),
       window=st.tuples(st.integers(0, 1000), st.integers(0, 1000)))
def test_chunk_merge_is_sorted_complete_and_windowed(chunks: list[list[int]],
                                                     window: tuple[int, int]) -> None:
    start, stop = min(window), max(window)
    refs = [ChunkRef(min(c), max(c), i, i) for i, c in enumerate(chunks)]
    loaded: Counter[int] = Counter()

    def load(ref: ChunkRef) -> list[tuple[object, int, bytes]]:
        loaded[ref.key] += 1
        return [(None, t, b"") for t in chunks[ref.key]]  # unsorted within a chunk

    got = [t for _, t, _ in merge_chunks(refs, load, start, stop)]  # type: ignore[arg-type]
    expected = sorted(t for c in chunks for t in c if start <= t < stop)
    assert got == expected
    assert all(n == 1 for n in loaded.values())  # each chunk read at most once
