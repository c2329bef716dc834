"""A SampleBlock pushed into the segmenter decides exactly what its samples pushed singly do."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from ikt_ros.records import (
    AudioFrames,
    BehaviorEventRecord,
    EventPhase,
    JointSample,
    SampleBlock,
    WrenchSample,
)
from ikt_ros.segmentation import Segmenter

MS = 1_000_000
NAN3 = np.full(3, np.nan)


def stream(seed: int, *, jitter_ms: int = 0) -> list[Any]:
    """Events (some broken: overlong, aborted, restarted), effort/force at 100 Hz, audio."""
    rng = np.random.default_rng(seed)
    items: list[Any] = []
    t = 1_000 * MS
    for trial in range(8):
        kind = rng.choice(["ok", "ok", "ok", "long", "abort", "restart"])
        start = t + int(rng.integers(50, 300)) * MS
        length = 2_500 * MS if kind == "long" else int(rng.integers(300, 900)) * MS
        end = start + length
        ident = {"robot": "toy", "behavior": "shake", "object_label": f"o{trial}",
                 "trial": trial}
        items.append(BehaviorEventRecord(t_ns=start, phase=EventPhase.START, **ident))
        if kind == "restart":
            items.append(BehaviorEventRecord(t_ns=start + 100 * MS, phase=EventPhase.START,
                                             **ident))
        closing = EventPhase.ABORT if kind == "abort" else EventPhase.END
        items.append(BehaviorEventRecord(t_ns=end, phase=closing, **ident))
        t = end
    stop = t + 500 * MS
    for ts in range(900 * MS, stop, 10 * MS):
        j = int(rng.integers(-jitter_ms, jitter_ms + 1)) * MS if jitter_ms else 0
        items.append(JointSample(t_ns=ts + j, position=NAN3, velocity=NAN3,
                                 effort=rng.normal(size=3)))
        items.append(WrenchSample(t_ns=ts + 5 * MS, force=rng.normal(size=3), torque=NAN3))
        if rng.random() < 0.05:  # a message recorded twice: same stamp, used once
            items.append(items[-1 - int(rng.integers(0, 2))])
    for ts in range(950 * MS, stop, 40 * MS):
        items.append(AudioFrames(t_ns=ts, samples=rng.normal(size=(160, 1)).astype(np.float32),
                                 rate_hz=4000))
    order = np.argsort([int(i.t_ns) + int(rng.integers(0, 60)) * MS for i in items],
                       kind="stable")
    return [items[i] for i in order]


def blocked(items: list[Any], seed: int) -> list[Any]:
    """The same arrival order with runs of same-modality samples grouped into blocks."""
    rng = np.random.default_rng(seed)
    out: list[Any] = []
    run: list[Any] = []

    def close() -> None:
        if not run:
            return
        if isinstance(run[0], JointSample):
            out.append(SampleBlock("effort", np.array([s.t_ns for s in run]),
                                   np.stack([s.effort for s in run])))
        else:
            out.append(SampleBlock("force", np.array([s.t_ns for s in run]),
                                   np.stack([s.force for s in run])))
        run.clear()

    limit = int(rng.integers(1, 12))
    for item in items:
        if isinstance(item, JointSample | WrenchSample):
            if run and (type(run[0]) is not type(item) or len(run) >= limit):
                close()
                limit = int(rng.integers(1, 12))
            run.append(item)
        else:
            close()
            out.append(item)
    close()
    return out


def run(items: list[Any], **kwargs: Any) -> tuple[list[Any], dict[str, int]]:
    seg = Segmenter(robot="toy", n_joints=3, max_trial_s=2.0, reorder_window_s=0.2, **kwargs)
    trials = []
    for item in items:
        trials += seg.push(item)
    trials += seg.finish()
    return trials, seg.report.summary()


def same(a: list[Any], b: list[Any]) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert (x.object_label, x.start_ns, x.end_ns, x.missing, x.gaps) == (
            y.object_label, y.start_ns, y.end_ns, y.missing, y.gaps)
        for name in ("effort_t_ns", "effort", "force_t_ns", "force", "audio"):
            np.testing.assert_array_equal(getattr(x, name), getattr(y, name))


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("kwargs", [{}, {"max_trial_mb": 0.012}, {"max_pending": 40}])
def test_blocks_equal_singles(seed: int, kwargs: dict[str, Any]) -> None:
    items = stream(seed, jitter_ms=15 if seed % 2 else 0)
    singles, report = run(items, **kwargs)
    blocks, block_report = run(blocked(items, seed), **kwargs)
    assert report == block_report
    assert report["duplicate_samples.force"] > 0
    same(singles, blocks)
    assert report.get("oversized" if kwargs.get("max_trial_mb") else "emitted", 0) > 0


def test_bad_and_late_blocks_are_counted() -> None:
    seg = Segmenter(robot="toy", n_joints=3, reorder_window_s=0.0)
    seg.push(SampleBlock("effort", np.array([10, 20]), np.zeros((2, 4))))  # wrong width
    seg.push(SampleBlock("force", np.array([100, 200]), np.zeros((2, 3))))
    seg.push(SampleBlock("force", np.array([50, 150, 250]), np.zeros((3, 3))))
    seg.finish()
    summary = seg.report.summary()
    assert summary["bad_samples.effort"] == 2
    assert summary["outside_samples.force"] == 3  # 100, 200, then 250; 50 and 150 were late
    assert summary["late_samples.force"] == 2


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("kwargs", [{}, {"max_trial_mb": 0.012}, {"max_pending": 40},
                                    {"reorder_window_s": 0.0}])
def test_push_all_equals_pushing_one_by_one(seed: int, kwargs: dict[str, Any]) -> None:
    """Runs of records handed over together (audio of one delivery, say) decide the same."""
    items = stream(seed, jitter_ms=15 if seed % 2 else 0)
    options = {"reorder_window_s": 0.2, **kwargs}

    class Counting(Segmenter):
        singly = 0

        def push(self, item: Any) -> list[Any]:
            self.singly += 1
            return super().push(item)

    def segmenter() -> Counting:
        return Counting(robot="toy", n_joints=3, max_trial_s=2.0, **options)

    one, together = segmenter(), segmenter()
    singles, groups = [], []
    rng = np.random.default_rng(seed)
    at = 0
    while at < len(items):
        group = items[at:at + int(rng.integers(1, 9))]
        at += len(group)
        if rng.random() < 0.8:  # most in stamp order, as one delivery's are
            group.sort(key=lambda item: int(item.t_ns))
        for item in group:
            singles += one.push(item)
        groups += together.push_all(group)
    singles += one.finish()
    groups += together.finish()
    assert one.report.summary() == together.report.summary()
    same(singles, groups)
    if "max_pending" not in kwargs and options["reorder_window_s"]:
        assert 0 < together.singly < len(items) / 2  # most groups went in at once
    audio_runs = [it for it in items if isinstance(it, AudioFrames)]
    fast = segmenter()
    assert fast.push_all(audio_runs[:5]) == []
    assert fast.pending == (5 if options["reorder_window_s"] else 0)  # 160 ms < the window


@pytest.mark.parametrize("seed", range(3))
def test_audio_runs_equal_their_chunks(seed: int) -> None:
    """An AudioRun (ikt extract's audio of one window) decides as its chunks one by one, also
    out of order and with late or repeated chunks among them."""
    from ikt_ros.records import AudioRun

    items = stream(seed, jitter_ms=15 if seed % 2 else 0)
    grouped: list[Any] = []
    at = 0
    rng = np.random.default_rng(seed)
    while at < len(items):
        group = items[at:at + int(rng.integers(1, 9))]
        at += len(group)
        audio = [it for it in group if isinstance(it, AudioFrames)]
        grouped += [it for it in group if not isinstance(it, AudioFrames)]
        if audio:
            grouped.append(AudioRun(tuple(audio)))
    flat = [f for it in grouped for f in (it.frames if isinstance(it, AudioRun) else (it,))]
    singles, report = run(flat)
    runs, run_report = run(grouped)
    assert report == run_report
    same(singles, runs)
    assert sum(isinstance(it, AudioRun) for it in grouped) > 3
