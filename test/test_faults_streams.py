"""Bad streams: clock jumps, NaN / Inf, flat-lined sensors, 1 kHz bursts and drops, audio formats.

Cases the segmentation and conversion tests already cover (out-of-order stamps, duplicate START,
END without START, zero-length trials, renamed / reordered / missing joints, empty arrays, MP3,
never-ending trials) are listed in docs/faults.md with their tests.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from faults_support import EVENTS, NS, T0, UR5, event, session, trials

from ikt_ros.extract import extract_bags
from ikt_ros.io import convert
from ikt_ros.io.bags import write_bag
from ikt_ros.io.inspect import inspect_bag
from ikt_ros.records import AudioFormat, EventPhase, JointSample, WrenchSample
from ikt_ros.segmentation import OutcomeKind, Segmenter, StreamItem, flat_modalities

MS = 1_000_000
J = len(UR5.joints)
S, E = EventPhase.START, EventPhase.END


def _joints(t0: int, t1: int, hz: float = 125.0) -> list[JointSample]:
    return [JointSample(t_ns=t, position=np.zeros(J), velocity=np.zeros(J),
                        effort=np.full(J, t / NS)) for t in range(t0, t1, int(NS / hz))]


def _trial(t0: int, obj: str, index: int, seconds: float = 1.0) -> list[StreamItem]:
    end = t0 + int(seconds * NS)
    return [event(t0, obj, index, S), *_joints(t0 - 200 * MS, end + 200 * MS),
            event(end, obj, index, E)]


def _run(segmenter: Segmenter, items: list[StreamItem]) -> list[tuple[str, int, int]]:
    out = []
    for item in items:
        out += [(t.object_label, t.trial, len(t.effort)) for t in segmenter.push(item)]
    out += [(t.object_label, t.trial, len(t.effort)) for t in segmenter.finish()]
    return out


# -- clock jumps --------------------------------------------------------------------------------


def test_clock_jump_back_restarts_segmentation() -> None:
    before = _trial(100 * NS, "a", 0)
    after = _trial(10 * NS, "b", 1)  # a looping replay: the clock starts over at 10 s
    items = sorted(before, key=lambda i: i.t_ns) + sorted(after, key=lambda i: i.t_ns)
    # Without jump detection the second loop is late: every record counted, nothing emitted.
    plain = Segmenter(robot="ur5", n_joints=J)
    assert _run(plain, items) == [("a", 0, 125)]
    assert plain.report.count(OutcomeKind.LATE_EVENT) == 2
    assert plain.report.late_samples["effort"] > 100
    # With it: the trial pending in the reorder heap is still emitted, then a fresh start.
    seg = Segmenter(robot="ur5", n_joints=J, time_jump_s=5.0)
    assert _run(seg, items) == [("a", 0, 125), ("b", 1, 125)]
    assert seg.report.time_jumps == 1 and seg.report.summary()["time_jumps"] == 1
    assert not seg.report.count(OutcomeKind.LATE_EVENT)


def test_clock_jump_inside_a_trial_discards_it_as_reset() -> None:
    seg = Segmenter(robot="ur5", n_joints=J, time_jump_s=5.0)
    cut = [i for i in sorted(_trial(100 * NS, "a", 0), key=lambda i: i.t_ns)
           if i.t_ns < 100 * NS + 600 * MS]  # the loop restarts before END
    after = sorted(_trial(10 * NS, "b", 1), key=lambda i: i.t_ns)
    assert _run(seg, cut + after) == [("b", 1, 125)]
    assert seg.report.count(OutcomeKind.RESET) == 1
    (reset,) = [o for o in seg.report.recent if o.kind is OutcomeKind.RESET]
    assert "jumped back" in reset.reason and reset.object_label == "a"


def test_recorded_replay_loop_is_extracted_with_a_note(tmp_path: Path) -> None:
    spans = trials(4)  # 6.5 s: the clock jumps back more than TIME_JUMP_S (5 s)
    first = session(spans)
    again = session([(s, e, o, i + 4) for s, e, o, i in spans])  # same stamps, next trials
    shift = 10 * NS  # logged 10 s later, stamped with the replayed clock
    bag = write_bag(tmp_path / "bag", first + [(t, ty, log + shift, m)
                                               for t, ty, log, m in again])
    dataset, summary = extract_bags([bag], UR5)
    assert summary.extracted == 8
    block = dataset.block("ur5", dataset.contexts("ur5")[0])
    assert sorted(block.trials.tolist()) == list(range(8))
    assert any("jumped back 1 time(s)" in n for n in summary.notes)


# -- NaN / Inf, flat-lined sensors -------------------------------------------------------------


def test_nan_and_inf_samples_are_counted_and_ignored(tmp_path: Path) -> None:
    msgs = []
    for i, (topic, msgtype, t, msg) in enumerate(session(trials(2))):
        if topic == "/joint_states" and i % 10 == 0:
            msg.effort = np.where(np.arange(J) == 2, np.nan, msg.effort)
        if topic == "/wrench" and i % 15 == 1:
            msg.wrench.force.x = float("inf")
        msgs.append((topic, msgtype, t, msg))
    dataset, summary = extract_bags([write_bag(tmp_path / "bag", msgs)], UR5)
    assert summary.extracted == 2
    for context in dataset.contexts("ur5"):
        assert np.all(np.isfinite(dataset.block("ur5", context).X))
    notes = "\n".join(summary.notes)
    assert "NaN/Inf values" in notes  # joint states, with a count
    assert "samples hold NaN/Inf force values (ignored in the bin means)" in notes


def test_flat_lined_sensor_is_kept_and_counted(tmp_path: Path) -> None:
    msgs = []
    for topic, msgtype, t, msg in session(trials(2)):
        if topic == "/wrench":  # a dead force sensor: all zeros
            msg = convert.wrench_msg(WrenchSample(t, np.zeros(3), np.zeros(3)))
        msgs.append((topic, msgtype, t, msg))
    dataset, summary = extract_bags([write_bag(tmp_path / "bag", msgs)], UR5)
    assert summary.extracted == 2
    assert summary.flat_lined.counts == {"force": 2}
    assert "flat-lined" in "\n".join(summary.lines())
    assert not summary.problems  # the features are kept: a warning, not a loss
    force = dataset.block("ur5", dataset.contexts("ur5")[1])
    assert force.X.shape == (2, 30) and not force.X.any()


def test_flat_modalities_need_every_channel_constant() -> None:
    seg = Segmenter(robot="ur5", n_joints=J)
    items = sorted(_trial(NS, "a", 0), key=lambda i: i.t_ns)
    (trial,) = [t for item in items for t in seg.push(item)] + seg.finish()
    assert flat_modalities(trial) == ()  # effort ramps
    still = [JointSample(t_ns=i.t_ns, position=i.position, velocity=i.velocity,
                         effort=np.ones(J)) if isinstance(i, JointSample) else i for i in items]
    (trial,) = [t for item in still for t in seg.push(item)] + seg.finish()
    assert flat_modalities(trial) == ("effort",)


# -- 1 kHz bursts and drops ----------------------------------------------------------------------


def test_1khz_bursts_keep_every_sample_and_drops_become_gaps() -> None:
    rng = np.random.default_rng(3)
    start, end = 2 * NS, 3 * NS
    stream = [s for s in _joints(NS, 4 * NS, hz=1000.0)
              if not start + 400 * MS <= s.t_ns < start + 700 * MS]  # 300 ms dropped
    bursts: list[StreamItem] = [event(start, "a", 0, S), event(end, "a", 0, E)]
    for k in range(0, len(stream), 100):  # delivered 100 at a time, shuffled within a burst
        burst = stream[k: k + 100]
        bursts += [burst[i] for i in rng.permutation(len(burst))]
    bursts.sort(key=lambda i: i.t_ns // (100 * MS))  # bursts in order, disorder < 100 ms
    seg = Segmenter(robot="ur5", n_joints=J, reorder_window_s=0.2, max_gap_s=0.05)
    (trial,) = [t for item in bursts for t in seg.push(item)] + seg.finish()
    assert len(trial.effort) == 700  # every sample of the second, minus the 300 dropped
    assert np.all(np.diff(trial.effort_t_ns) > 0)
    (gap,) = trial.gaps
    assert gap.modality == "effort" and 0.29 < gap.duration_s < 0.31
    assert seg.report.gap_trials == {"effort": 1} and not seg.report.late_samples


def test_bursty_1khz_bag_extracts_with_the_gap_counted(tmp_path: Path) -> None:
    spans = trials(2)
    msgs = [m for m in session(spans) if m[0] == EVENTS]
    for k, t in enumerate(range(T0, spans[-1][1] + NS // 2, MS)):  # 1 kHz stamps
        if spans[1][0] + 200 * MS <= t < spans[1][0] + 500 * MS:
            continue  # 300 ms dropped inside trial 1
        log = t - t % (100 * MS) + 100 * MS  # logged in bursts every 100 ms
        js = JointSample(t_ns=t, position=np.zeros(J), velocity=np.zeros(J),
                         effort=np.sin(np.arange(J) + k / 100))
        msgs.append(("/joint_states", "sensor_msgs/msg/JointState", log,
                     convert.joint_state_msg(js, UR5.joints)))
    bag = write_bag(tmp_path / "bag", sorted(msgs, key=lambda m: m[2]))
    report = inspect_bag(bag)
    (states,) = [t for t in report.topics if t.topic == "/joint_states"]
    assert states.rate_source == "header" and 990 < (states.rate_hz or 0) < 1010
    dataset, summary = extract_bags([bag], UR5)
    assert summary.extracted == 2 and summary.samples["gap_trials.effort"] == 1
    assert np.all(np.isfinite(dataset.block("ur5", dataset.contexts("ur5")[0]).X))
    assert not summary.lost_samples()  # the bursts are within the reorder window


# -- audio formats -------------------------------------------------------------------------------


def _with_info(fmt: AudioFormat) -> list[tuple[str, str, int, object]]:
    msgs = [m for m in session(trials(2), audio=True) if m[0] != "/audio/audio_info"]
    info = ("/audio/audio_info", "audio_common_msgs/msg/AudioInfo", T0,
            convert.audio_info_msg(fmt))
    return [*msgs, info]


def test_wrong_audio_sample_rate_is_reported(tmp_path: Path) -> None:
    wrong = AudioFormat(channels=1, rate_hz=8000, sample_format="S16LE", coding_format="wave")
    bag = write_bag(tmp_path / "bag", sorted(_with_info(wrong), key=lambda m: m[2]))
    report = inspect_bag(bag)
    assert any("/audio/audio_stamped: the stamps advance 16000 samples per second, AudioInfo "
               "says 8000 Hz" in p for p in report.problems)
    _, summary = extract_bags([bag], UR5)
    assert any("the stamps advance 16000 samples per second, the audio format says 8000 Hz"
               in n for n in summary.notes)


@pytest.mark.parametrize(("fmt", "reason"), [
    (AudioFormat(channels=1, rate_hz=16000, sample_format="S13LE", coding_format="wave"),
     "S13LE"),
    (AudioFormat(channels=1, rate_hz=0, sample_format="S16LE", coding_format="wave"),
     "sample_rate"),
    (AudioFormat(channels=0, rate_hz=16000, sample_format="S16LE", coding_format="wave"),
     "channels"),
])
def test_unusable_audio_format_is_counted_and_other_modalities_kept(
        tmp_path: Path, fmt: AudioFormat, reason: str) -> None:
    msgs = sorted(_with_info(fmt), key=lambda m: m[2])
    n_audio = sum(m[0] == "/audio/audio_stamped" for m in msgs)
    dataset, summary = extract_bags([write_bag(tmp_path / "bag", msgs)], UR5)
    assert summary.failed_messages.counts == {"/audio/audio_info": 1,
                                              "/audio/audio_stamped": n_audio}
    assert reason in summary.failed_messages.first["/audio/audio_info"]
    assert [c.key for c in dataset.contexts("ur5")] == ["shake-effort", "shake-force"]
    assert summary.problems
