"""Streaming segmentation of sensor records into trials (ikt_ros.segmentation)."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ikt_ros.config import load_profile
from ikt_ros.errors import ConfigError
from ikt_ros.records import (
    AudioFrames,
    BehaviorEventRecord,
    EventPhase,
    JointSample,
    Trial,
    WrenchSample,
)
from ikt_ros.segmentation import (
    Outcome,
    OutcomeKind,
    Segmenter,
    StreamItem,
    merge_by_stamp,
    segment_stream,
)

NS = 1_000_000_000
MS = 1_000_000
J = 6
AUDIO_HZ = 1000  # low rate: exact float32 sample values (= global sample index) stay cheap
CHUNK = 100  # samples per AudioFrames (100 ms)
S, E, A = EventPhase.START, EventPhase.END, EventPhase.ABORT


def event(t_ns: int, phase: EventPhase, trial: int = 0, behavior: str = "shake",
          obj: str = "red-rice-100g", robot: str = "ur5") -> BehaviorEventRecord:
    return BehaviorEventRecord(t_ns=t_ns, robot=robot, behavior=behavior, object_label=obj,
                               trial=trial, phase=phase)


def joints(t0: int, t1: int, hz: float = 125.0) -> list[JointSample]:
    return [JointSample(t_ns=int(t), position=np.zeros(J), velocity=np.zeros(J),
                        effort=np.full(J, t / NS)) for t in range(t0, t1, int(NS / hz))]


def wrenches(t0: int, t1: int, hz: float = 125.0) -> list[WrenchSample]:
    return [WrenchSample(t_ns=int(t), force=np.array([t / NS, 1.0, -2.0]), torque=np.zeros(3))
            for t in range(t0, t1, int(NS / hz))]


def audio(t0_s: float, t1_s: float, rate: int = AUDIO_HZ, chunk: int = CHUNK,
          channels: int = 1) -> list[AudioFrames]:
    """Chunks whose sample values are the global sample index (index 0 at t = 0)."""
    out = []
    for first in range(int(t0_s * rate), int(t1_s * rate), chunk):
        values = np.arange(first, first + chunk, dtype=np.float32)
        samples = np.repeat(values[:, None], channels, axis=1)
        out.append(AudioFrames(t_ns=first * NS // rate, samples=samples, rate_hz=rate))
    return out


def sensors(t0: int, t1: int) -> list[StreamItem]:
    items: list[StreamItem] = [*joints(t0, t1), *wrenches(t0, t1), *audio(t0 / NS, t1 / NS)]
    return sorted(items, key=lambda r: r.t_ns)


def make_segmenter(**kwargs: Any) -> Segmenter:
    options: dict[str, Any] = {"robot": "ur5", "n_joints": J, "max_trial_s": 30.0,
                               "reorder_window_s": 0.5}
    options.update(kwargs)
    return Segmenter(**options)


def run(
    items: Iterable[StreamItem], seg: Segmenter | None = None
) -> tuple[list[Trial], Segmenter]:
    seg = seg or make_segmenter()
    return list(segment_stream(items, seg)), seg


def ordered(
    events: Sequence[BehaviorEventRecord], samples: Sequence[StreamItem]
) -> list[StreamItem]:
    return list(merge_by_stamp(events, samples))


def trial_key(trial: Trial) -> tuple[object, ...]:
    return (trial.robot, trial.behavior, trial.object_label, trial.trial, trial.start_ns,
            trial.end_ns, trial.effort_t_ns.tobytes(), trial.effort.tobytes(),
            trial.force_t_ns.tobytes(), trial.force.tobytes(), trial.audio.tobytes(),
            trial.audio_rate_hz, trial.audio_t_ns, trial.missing, trial.gaps)


def kinds(seg: Segmenter) -> dict[str, int]:
    return {k.value: n for k, n in seg.report.counts.items() if n}


# -- the normal case ------------------------------------------------------------------------------

def test_one_trial_is_cut_exactly() -> None:
    start, end = 1 * NS + 50 * MS, 3 * NS + 50 * MS  # 1.05 s .. 3.05 s, inside audio chunks
    trials, seg = run(ordered([event(start, S), event(end, E)], sensors(0, 5 * NS)))
    assert len(trials) == 1
    trial = trials[0]
    assert (trial.robot, trial.behavior, trial.object_label, trial.trial) == (
        "ur5", "shake", "red-rice-100g", 0)
    assert trial.start_ns == start and trial.end_ns == end and trial.duration_s == 2.0
    # 125 Hz = 8 ms: stamps 1.056 s .. 3.048 s, i.e. start <= t < end.
    assert trial.effort_t_ns[0] == 1056 * MS and trial.effort_t_ns[-1] == 3048 * MS
    assert trial.effort.shape == (250, J) and trial.force.shape == (250, 3)
    np.testing.assert_array_equal(trial.effort[:, 0], trial.effort_t_ns / NS)
    # Audio: samples 1050 .. 3049 (value = global sample index), first stamped at START.
    assert trial.audio_rate_hz == AUDIO_HZ and trial.audio.dtype == np.float32
    np.testing.assert_array_equal(trial.audio, np.arange(1050, 3050, dtype=np.float32))
    assert trial.audio_t_ns == start
    assert trial.missing == () and trial.gaps == ()
    assert kinds(seg) == {"emitted": 1}
    assert seg.report.recent[-1].kind is OutcomeKind.EMITTED
    assert seg.buffered == 0 and seg.pending == 0 and seg.audio_tail == 0


def test_trial_is_emitted_once_the_stream_passes_end_plus_window() -> None:
    seg = make_segmenter(reorder_window_s=0.2)
    start, end = 1 * NS, 2 * NS
    emitted_at = []
    for item in ordered([event(start, S), event(end, E)], sensors(0, 4 * NS)):
        if seg.push(item):
            emitted_at.append(item.t_ns)
    assert len(emitted_at) == 1 and end + 200 * MS < emitted_at[0] <= end + 210 * MS
    assert seg.buffered == 0


def test_back_to_back_trials_share_the_boundary_and_the_straddling_audio_chunk() -> None:
    t1, t2, t3 = 1050 * MS, 2050 * MS, 3050 * MS
    events = [event(t1, S, 0), event(t2, E, 0), event(t2, S, 1), event(t3, E, 1)]
    trials, seg = run(ordered(events, sensors(0, 4 * NS)))
    assert [t.trial for t in trials] == [0, 1]
    np.testing.assert_array_equal(trials[0].audio, np.arange(1050, 2050, dtype=np.float32))
    np.testing.assert_array_equal(trials[1].audio, np.arange(2050, 3050, dtype=np.float32))
    assert trials[0].effort_t_ns[-1] < t2 <= trials[1].effort_t_ns[0]
    assert kinds(seg) == {"emitted": 2}


def test_multichannel_audio_is_downmixed_by_mean() -> None:
    chunks = audio(0.0, 3.0, channels=2)
    chunks = [AudioFrames(c.t_ns, c.samples * np.array([1.0, 3.0], np.float32), c.rate_hz)
              for c in chunks]  # channel 1 = 3 x channel 0, mean = 2 x channel 0
    trials, _ = run(ordered([event(NS, S), event(2 * NS, E)], chunks))
    np.testing.assert_array_equal(trials[0].audio, 2 * np.arange(1000, 2000, dtype=np.float32))
    assert trials[0].missing == ("effort", "force")


def test_audio_with_jittered_stamps_is_laid_out_by_sample_count() -> None:
    rng = np.random.default_rng(3)
    chunks = [AudioFrames(c.t_ns + int(rng.integers(-5, 5)) * MS if i else c.t_ns,
                          c.samples, c.rate_hz) for i, c in enumerate(audio(0.0, 4.0))]
    chunks.sort(key=lambda c: c.t_ns)
    trials, _ = run(ordered([event(NS, S), event(3 * NS, E)], chunks))
    # +-5 ms stamp jitter per chunk: the median anchor puts the cut within a sample or two.
    audio_ = trials[0].audio
    assert abs(audio_[0] - 1000) <= 2 and abs(audio_.size - 2000) <= 1
    np.testing.assert_array_equal(np.diff(audio_), 1.0)  # contiguous, nothing lost
    assert trials[0].gaps == ()


# -- the documented outcomes ----------------------------------------------------------------------

def test_out_of_order_within_the_window_gives_the_same_trial() -> None:
    events = [event(NS, S), event(3 * NS, E)]
    reference, _ = run(ordered(events, sensors(0, 5 * NS)))
    # Force arrives 300 ms late, audio 150 ms late, END 400 ms late: still within 0.5 s.
    delay = {JointSample: 0, WrenchSample: 300 * MS, AudioFrames: 150 * MS,
             BehaviorEventRecord: 0}
    items = ordered(events, sensors(0, 5 * NS))
    arrival = sorted(
        items, key=lambda r: r.t_ns + delay[type(r)] + (400 * MS if r is events[1] else 0))
    assert arrival != items
    trials, seg = run(arrival)
    assert [trial_key(t) for t in trials] == [trial_key(t) for t in reference]
    assert sum(seg.report.late_samples.values()) == 0


def test_samples_later_than_the_window_are_dropped_and_counted() -> None:
    events = [event(NS, S), event(3 * NS, E)]
    haptic = sorted([*joints(0, 5 * NS), *wrenches(0, 5 * NS)], key=lambda r: r.t_ns)
    items = ordered(events, haptic)
    late = [w for w in items if isinstance(w, WrenchSample) and 2 * NS <= w.t_ns < 2100 * MS]
    arrival = [r for r in items if not any(r is w for w in late)]
    cut = next(i for i, r in enumerate(arrival) if r.t_ns >= 2700 * MS)
    arrival[cut:cut] = late  # 13 wrench samples arrive 0.6-0.7 s late
    trials, seg = run(arrival)
    assert seg.report.late_samples == {"force": len(late)}
    assert len(trials[0].force) == 250 - len(late)
    # The dropped samples leave a 112 ms hole (> max_gap_s = 100 ms) between 1.992 and 2.104 s.
    assert [(g.modality, g.start_ns, g.end_ns) for g in trials[0].gaps] == [
        ("force", 1992 * MS, 2104 * MS)]


def test_gap_is_flagged_in_the_trial() -> None:
    samples = [r for r in sensors(0, 5 * NS)
               if not (isinstance(r, WrenchSample) and 1500 * MS < r.t_ns < 1800 * MS)
               and not (isinstance(r, AudioFrames) and 2 * NS <= r.t_ns < 2300 * MS)]
    trials, seg = run(ordered([event(NS, S), event(3 * NS, E)], samples))
    trial = trials[0]
    assert [(g.modality, g.start_ns, g.end_ns) for g in trial.gaps] == [
        ("force", 1496 * MS, 1800 * MS), ("audio", 2 * NS, 2300 * MS)]
    # The audio gap is zero filled, so the timeline stays aligned.
    assert trial.audio.size == 2000 and trial.audio[1500] == 2500.0
    np.testing.assert_array_equal(trial.audio[1000:1300], 0.0)
    assert seg.report.gap_trials == {"force": 1, "audio": 1}
    assert "force gap 0.304 s" in seg.report.recent[-1].reason


def test_duplicate_start_discards_the_first_trial_as_restarted() -> None:
    events = [event(NS, S, 0), event(2 * NS, S, 0), event(3 * NS, E, 0)]
    trials, seg = run(ordered(events, sensors(0, 5 * NS)))
    assert len(trials) == 1 and trials[0].start_ns == 2 * NS
    assert kinds(seg) == {"restarted": 1, "emitted": 1}
    restarted = seg.report.recent[0]
    assert restarted.kind is OutcomeKind.RESTARTED and restarted.start_ns == NS


def test_end_without_start_is_ignored_and_counted() -> None:
    trials, seg = run(ordered([event(NS, E)], sensors(0, 2 * NS)))
    assert trials == [] and kinds(seg) == {"end_without_start": 1}
    trials, seg = run(ordered([event(NS, A)], sensors(0, 2 * NS)))
    assert trials == [] and kinds(seg) == {"abort_without_start": 1}


@pytest.mark.parametrize(
    "end_event",
    [event(3 * NS, E, trial=1), event(3 * NS, E, behavior="drop"), event(3 * NS, E, obj="other")],
)
def test_end_not_matching_the_start_discards_the_trial(end_event: BehaviorEventRecord) -> None:
    trials, seg = run(ordered([event(NS, S), end_event], sensors(0, 5 * NS)))
    assert trials == [] and kinds(seg) == {"mismatched_end": 1}
    assert "does not match" in seg.report.recent[0].reason
    assert seg.buffered == 0


def test_abort_discards_the_trial() -> None:
    events = [event(NS, S), event(2 * NS, A), event(3 * NS, S, 1), event(4 * NS, E, 1)]
    trials, seg = run(ordered(events, sensors(0, 5 * NS)))
    assert [t.trial for t in trials] == [1]
    assert kinds(seg) == {"aborted": 1, "emitted": 1}


def test_zero_length_trial_is_discarded() -> None:
    trials, seg = run(ordered([event(NS, S), event(NS, E)], sensors(0, 2 * NS)))
    assert trials == [] and kinds(seg) == {"zero_length": 1}


def test_missing_modality_is_named() -> None:
    trials, seg = run(ordered([event(NS, S), event(2 * NS, E)], joints(0, 3 * NS)))
    assert trials[0].missing == ("audio", "force")
    assert trials[0].force.shape == (0, 3) and trials[0].audio.shape == (0,)
    assert trials[0].audio_rate_hz == 0 and trials[0].audio_t_ns == NS
    assert seg.report.missing_modalities == {"audio": 1, "force": 1}
    assert seg.report.recent[-1].missing == ("audio", "force")
    trials, _ = run(ordered([event(NS, S), event(2 * NS, E)], wrenches(0, 3 * NS)))
    assert trials[0].missing == ("audio", "effort") and trials[0].effort.shape == (0, J)


def test_stream_without_end_is_closed_at_max_trial_s() -> None:
    seg = make_segmenter(max_trial_s=2.0, reorder_window_s=0.1)
    sizes = []
    events = [event(NS, S), event(8 * NS, E)]
    for item in ordered(events, sensors(0, 10 * NS)):
        assert seg.push(item) == []
        sizes.append(seg.buffered)
    assert kinds(seg) == {"overlong": 1, "stale_end": 1}
    overlong = seg.report.recent[0]
    assert overlong.t_ns == 3 * NS and "max_trial_s=2" in overlong.reason
    assert max(sizes) <= 2.2 * (125 + 125 + AUDIO_HZ / CHUNK)  # bounded by max_trial_s
    assert seg.buffered == 0 and not seg.is_open


def test_overlong_is_closed_by_a_timer_tick_without_records() -> None:
    seg = make_segmenter(max_trial_s=1.0, reorder_window_s=0.0)
    seg.push(event(NS, S))
    assert seg.is_open
    seg.advance_to(1900 * MS)
    assert seg.is_open
    seg.advance_to(2001 * MS)
    assert not seg.is_open and kinds(seg) == {"overlong": 1}


def test_stream_ending_with_an_open_trial() -> None:
    trials, seg = run(ordered([event(NS, S)], sensors(0, 3 * NS)))
    assert trials == [] and kinds(seg) == {"unfinished": 1}
    assert seg.buffered == seg.pending == seg.audio_tail == 0


def test_events_of_another_robot_are_ignored() -> None:
    events = [event(NS, S, robot="baxter"), event(2 * NS, E, robot="baxter")]
    trials, seg = run(ordered(events, sensors(0, 3 * NS)))
    assert trials == [] and kinds(seg) == {"foreign_robot": 2}
    trials, _ = run(ordered([event(NS, S, robot=""), event(2 * NS, E, robot="")],
                            sensors(0, 3 * NS)))
    assert len(trials) == 1 and trials[0].robot == "ur5"


def test_late_event_is_counted() -> None:
    seg = make_segmenter(reorder_window_s=0.1)
    for item in sensors(0, 2 * NS):
        seg.push(item)
    seg.push(event(NS, S))
    assert kinds(seg) == {"late_event": 1} and not seg.is_open


def test_malformed_samples_are_dropped_and_counted() -> None:
    bad = JointSample(t_ns=1500 * MS, position=np.zeros(3), velocity=np.zeros(3),
                      effort=np.zeros(3))
    bad_audio = AudioFrames(t_ns=1500 * MS, samples=np.zeros((0, 1), np.float32), rate_hz=1000)
    other_rate = AudioFrames(t_ns=1650 * MS, samples=np.zeros(10, np.float32), rate_hz=8000)
    items = ordered([event(NS, S), event(2 * NS, E)], [*sensors(0, 3 * NS)])
    items[10:10] = [bad, bad_audio, other_rate]
    trials, seg = run(items)
    assert trials[0].effort.shape == (125, J)
    assert seg.report.bad_samples == {"effort": 1, "audio": 2}


def test_reset_discards_everything() -> None:
    seg = make_segmenter()
    for item in ordered([event(NS, S)], sensors(0, 2 * NS)):
        seg.push(item)
    assert seg.is_open and seg.buffered > 0 and seg.pending > 0
    seg.reset()
    assert kinds(seg) == {"reset": 1}
    assert seg.buffered == seg.pending == seg.audio_tail == 0
    # After a reset (e.g. a clock jump back), earlier stamps are accepted again.
    trials, _ = run(ordered([event(NS, S), event(2 * NS, E)], sensors(0, 3 * NS)), seg)
    assert len(trials) == 1


def test_outcome_callback_and_bounded_log() -> None:
    seen: list[Outcome] = []
    seg = make_segmenter(log_size=2, on_outcome=seen.append)
    events = [event(t * NS, E) for t in range(1, 6)]
    run(ordered(events, []), seg)
    assert len(seen) == 5 and len(seg.report.recent) == 2
    assert seg.report.count("end_without_start") == 5
    assert seg.report.summary() == {"end_without_start": 5}


def test_idle_memory_is_bounded_by_the_reorder_window() -> None:
    seg = make_segmenter(reorder_window_s=0.25)
    peak = 0
    for item in sensors(0, 20 * NS):
        seg.push(item)
        peak = max(peak, seg.pending + seg.buffered + seg.audio_tail)
    assert seg.buffered == 0
    assert peak <= 0.25 * (125 + 125 + AUDIO_HZ / CHUNK) + 4
    assert seg.report.outside_samples["effort"] > 2000


def test_zero_window_with_merged_streams_and_profile() -> None:
    profile = load_profile("ur5")
    seg = Segmenter.from_profile(profile, reorder_window_s=0.0)
    assert seg.n_joints == 6 and seg.max_trial_s == profile.max_trial_s
    # Events first in the merge: a sample stamped exactly at START belongs to the trial.
    trials, _ = run(ordered([event(NS, S), event(2 * NS, E)], sensors(0, 3 * NS)), seg)
    assert trials[0].effort_t_ns[0] == NS and trials[0].effort_t_ns[-1] == 2 * NS - 8 * MS


@pytest.mark.parametrize(
    "kwargs",
    [{"n_joints": 0}, {"n_joints": True}, {"max_trial_s": 0.0}, {"reorder_window_s": -1.0},
     {"max_gap_s": 0.0}, {"log_size": -1}, {"max_trial_s": math.nan},
     {"reorder_window_s": math.inf}],
)
def test_bad_parameters(kwargs: dict[str, Any]) -> None:
    with pytest.raises(ConfigError, match="segmenter"):
        make_segmenter(**kwargs)


# -- properties -----------------------------------------------------------------------------------

KINDS = ("ok", "ok", "abort", "mismatch", "restart", "zero", "stray_end")


@st.composite
def scripts(draw: st.DrawFn) -> tuple[list[BehaviorEventRecord], int]:
    """A random sequence of trials (some anomalous) on a 10 ms grid; returns events and end."""
    t = draw(st.integers(0, 50)) * 10 * MS
    events: list[BehaviorEventRecord] = []
    for index in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(KINDS))
        duration = draw(st.integers(10, 150)) * 10 * MS
        behavior = draw(st.sampled_from(("shake", "drop")))
        if kind == "stray_end":
            events.append(event(t, E, index, behavior))
        elif kind == "restart":
            events += [event(t, S, index, behavior), event(t + duration // 2, S, index, behavior),
                       event(t + duration, E, index, behavior)]
        else:
            end_phase = A if kind == "abort" else E
            end_trial = index + 1 if kind == "mismatch" else index
            t_end = t if kind == "zero" else t + duration
            events += [event(t, S, index, behavior), event(t_end, end_phase, end_trial, behavior)]
        t += duration + draw(st.integers(0, 50)) * 10 * MS  # 0: back to back
    return events, t + NS


@settings(max_examples=40, deadline=None)
@given(script=scripts(), seed=st.integers(0, 2**31 - 1), window_s=st.sampled_from([0.05, 0.3]))
def test_any_arrival_order_within_the_window_gives_the_same_trials(
    script: tuple[list[BehaviorEventRecord], int], seed: int, window_s: float
) -> None:
    events, t_end = script
    items = ordered(events, sensors(0, t_end))
    reference, ref_seg = run(items, make_segmenter(reorder_window_s=window_s))

    rng = np.random.default_rng(seed)
    window = int(window_s * NS)
    delays = rng.integers(0, window, len(items))
    # One stream's events keep their order among equal stamps (one publisher).
    event_delay = {e.t_ns: int(rng.integers(0, window)) for e in events}
    keys = [r.t_ns + (event_delay[r.t_ns] if isinstance(r, BehaviorEventRecord) else int(d))
            for r, d in zip(items, delays, strict=True)]
    arrival = [items[i] for i in sorted(range(len(items)), key=lambda i: (keys[i], i))]

    seg = make_segmenter(reorder_window_s=window_s)
    trials: list[Trial] = []
    max_items = (window_s + 1.5 + 0.05) * (125 + 125 + AUDIO_HZ / CHUNK)
    for item in arrival:
        trials += seg.push(item)
        assert seg.buffered + seg.pending <= max_items  # bounded: a trial is at most 1.5 s
        if not seg.is_open:
            assert seg.buffered == 0
    trials += seg.finish()
    assert seg.buffered == seg.pending == seg.audio_tail == 0

    assert [trial_key(t) for t in trials] == [trial_key(t) for t in reference]
    assert seg.report.counts == ref_seg.report.counts
    assert sum(seg.report.late_samples.values()) == 0
    n_ok = sum(1 for e in events if e.phase is E) - sum(
        ref_seg.report.counts[k] for k in (OutcomeKind.MISMATCHED_END, OutcomeKind.ZERO_LENGTH,
                                           OutcomeKind.END_WITHOUT_START, OutcomeKind.STALE_END))
    assert len(trials) == n_ok
    for trial in trials:  # every trial holds exactly its interval of each stream
        assert np.all((trial.effort_t_ns >= trial.start_ns) & (trial.effort_t_ns < trial.end_ns))
        first = -(-trial.start_ns * AUDIO_HZ // NS)
        last = -(-trial.end_ns * AUDIO_HZ // NS)
        np.testing.assert_array_equal(trial.audio, np.arange(first, last, dtype=np.float32))
