"""The batch form of :class:`~ikt_ros.extract_stream.RecordStream`: joint states, wrenches and
audio decoded a run at a time (``ikt extract``'s default; ``--no-batch`` is the other).

The messages of the joint-state, wrench and audio connections are collected for ``span_s`` of
log time (at most ``max_run`` of them) and decoded with
:func:`~ikt_ros.io.batch_decode.decode_run`. Joint states and wrenches are converted with the
converters' rules applied to whole arrays (:func:`~ikt_ros.io.convert.convert_joint_block`;
NaN/Inf wrench values become NaN and are counted as before) and handed on as
:class:`~ikt_ros.records.SampleBlock` s, which the segmenter treats exactly as their samples one
by one; audio chunks go through the audio decoder one by one, as before. Events and audio info
are converted message by message, in log-time order; the runs therefore reach the segmenter up
to ``span_s`` after the records around them, inside its reorder window (``ikt extract`` keeps
``span_s`` at most half of it; the segmenter gives the same trials for any such order, see
:mod:`ikt_ros.segmentation`).

Whatever the batch path does not take goes the per-message way, with the same errors and counts:
ROS 1 bags, a type whose embedded definition is not the standard one, a message the batch
decoder hands back (:class:`~ikt_ros.io.batch_decode.Single`), and a run of messages that the
converters would reject (repeated joint names, an array longer than the names, a nanosec
field out of range).
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np

from ikt_ros import extract_stream
from ikt_ros.errors import DataLossError, MessageError
from ikt_ros.extract_stream import _PROGRESS_EVERY, AUDIO_INFO_WAIT_S, RecordStream
from ikt_ros.io.audio import PcmDecoder
from ikt_ros.io.batch_decode import AudioBlock, JointStateBlock, Single, WrenchBlock, decode_run
from ikt_ros.io.convert import NS_PER_S, convert_joint_block
from ikt_ros.records import SampleBlock
from ikt_ros.segmentation import StreamItem

__all__ = ["BatchRecordStream"]

BATCHED = ("joint_states", "wrench")
"""Stream keys decoded in runs."""


class BatchRecordStream(RecordStream):
    """:class:`RecordStream` with joint states and wrenches in blocks (module docstring)."""

    span_s = 0.5
    """Log time a run may cover (s); ``ikt extract`` caps it at half the reorder window (1 s)."""
    max_run = 2048

    def __iter__(self) -> Iterator[StreamItem]:
        bag, plan = self.bag, self.plan
        conns = [c for c in bag.select(plan.topics.values())
                 if c.msgtype in plan.types.get(self._keys[c.topic], (c.msgtype,))]
        handlers = {id(c): (c.topic, c.msgtype, getattr(self, f"_on_{self._keys[c.topic]}"))
                    for c in conns}
        batched = {id(c) for c in conns
                   if self._keys[c.topic] in BATCHED and bag.batch_decodable(c.msgtype)}
        audio = {id(c) for c in conns
                 if self._keys[c.topic] == "audio" and bag.batch_decodable(c.msgtype)}
        self._templates: dict[int, list[Any]] = {}
        runs: dict[int, list[bytes]] = {}
        logs: dict[int, list[int]] = {}  # log times of the queued audio messages
        run_start: int | None = None
        queued = 0
        span_ns = round(self.span_s * NS_PER_S)
        unreported = 0
        # the per-message path's cap, read where it reads it (a test lowers it there)
        cap = int(vars(extract_stream)["MAX_MESSAGE_BYTES"])
        for conn, t_log, raw in bag.raw_messages(conns):
            self.messages += 1
            unreported += 1
            if unreported >= _PROGRESS_EVERY and self.progress is not None:
                self.progress(unreported)
                unreported = 0
            if len(raw) > cap:  # refused undecoded, as on the per-message path
                self.summary.failed_messages.add(
                    conn.topic, f"a message of {len(raw)} bytes, more than the {cap}-byte cap "
                    "(ikt_ros.limits.MAX_MESSAGE_BYTES); skipped undecoded")
                continue
            if id(conn) in batched or id(conn) in audio:
                if run_start is None:
                    run_start = t_log
                runs.setdefault(id(conn), []).append(raw)
                if id(conn) in audio:
                    logs.setdefault(id(conn), []).append(t_log)
                queued += 1
                if queued >= self.max_run or t_log - run_start > span_ns:
                    yield from self._out(self._flush(runs, handlers, logs))
                    runs, logs, run_start, queued = {}, {}, None, 0
                    if self._held and self._held_since is not None and self._held_limit(t_log):
                        yield from self._give_up_waiting(
                            f"none arrived within {AUDIO_INFO_WAIT_S:g} s of the first audio")
                continue
            yield from self._out(self._single(handlers[id(conn)], t_log, raw))
            if self._held and self._held_since is not None and self._held_limit(t_log):
                yield from self._give_up_waiting("none arrived within "
                                                 f"{AUDIO_INFO_WAIT_S:g} s of the first audio")
        yield from self._out(self._flush(runs, handlers, logs))
        yield from self._end_of_bag(unreported)

    def _out(self, items: Iterator[StreamItem]) -> Iterator[StreamItem]:
        for item in items:
            if self._held:
                self._hold(item)
            else:
                yield item

    def _single(self, handler: tuple[str, str, Any], t_log: int,
                raw: bytes | memoryview) -> Iterator[StreamItem]:
        """One message the per-message way (RecordStream's), failures counted."""
        topic, msgtype, on_message = handler
        try:
            msg = self.bag.deserialize(raw, msgtype)
            yield from list(on_message(t_log, msg))
        except (DataLossError, MessageError) as err:
            self.summary.failed_messages.add(topic, str(err))

    def _audio(self, handler: tuple[str, str, Any], key: int, raws: list[bytes],
               t_logs: list[int]) -> Iterator[StreamItem]:
        """A run of one connection's audio messages, in order, decoded without rosbags where
        it can be (one :func:`decode_run` for the run); each chunk is decoded by itself, as on
        the per-message path (the segmenter counts chunks)."""
        at = 0
        for block in decode_run(handler[1], raws, self._templates.setdefault(key, [])):
            if isinstance(block, Single):
                yield from self._single(handler, t_logs[at], block.raw)
                at += 1
                continue
            assert isinstance(block, AudioBlock)
            n, first = block.n, at
            at += n
            decoder = self._decoder
            if (not block.stamped or self._held or self._audio_error
                    or not isinstance(decoder, PcmDecoder)
                    or np.any((block.nanosec < 0) | (block.nanosec >= NS_PER_S))):
                for i in range(n):
                    yield from self._audio_one(handler, block, i, t_logs[first + i],
                                               raws[first + i])
                continue
            rate = int(decoder.format.rate_hz)
            for i in range(n):
                data, t_ns = block.data[i], int(block.t_ns[i])
                try:
                    frames = decoder.decode(data.tobytes(), t_ns)
                except MessageError as err:
                    self.summary.failed_messages.add(handler[0], str(err))
                    continue
                if frames is not None:
                    self._clock_audio(t_ns, len(frames.samples), rate)
                    yield frames

    def _audio_one(self, handler: tuple[str, str, Any], block: AudioBlock, i: int, t_log: int,
                   raw: bytes | memoryview) -> Iterator[StreamItem]:
        """Message ``i`` of ``block`` by itself (the per-message rules)."""
        if block.stamped and not 0 <= int(block.nanosec[i]) < NS_PER_S:
            yield from self._single(handler, t_log, raw)
            return
        t_ns = int(block.t_ns[i]) if block.stamped else None
        try:
            yield from list(self._on_audio_payload(t_log, t_ns, block.data[i].tobytes()))
        except (DataLossError, MessageError) as err:
            self.summary.failed_messages.add(handler[0], str(err))

    def _flush(self, runs: dict[int, list[bytes]], handlers: dict[int, tuple[str, str, Any]],
               logs: dict[int, list[int]]) -> Iterator[StreamItem]:
        for key, raws in runs.items():
            msgtype = handlers[key][1]
            if key in logs:
                yield from self._audio(handlers[key], key, raws, logs[key])
                continue
            at = 0  # (the joint-state and wrench handlers do not read the log time: 0 below)
            for block in decode_run(msgtype, raws, self._templates.setdefault(key, [])):
                if isinstance(block, Single):
                    at += 1
                    yield from self._single(handlers[key], 0, block.raw)
                    continue
                mine = raws[at:at + block.n]
                at += block.n
                converted = self._convert(block)
                if converted is None:  # the converters reject these: count each as they do
                    for raw in mine:
                        yield from self._single(handlers[key], 0, raw)
                elif converted.stamps.size:
                    yield converted

    def _convert(self, block: Any) -> SampleBlock | None:
        """A decoded block -> a SampleBlock (``None``: go per message; empty: nothing to add)."""
        if np.any((block.nanosec < 0) | (block.nanosec >= NS_PER_S)):
            return None
        stamps = block.t_ns
        if isinstance(block, JointStateBlock):
            values = {"position": block.position, "velocity": block.velocity,
                      "effort": block.effort}
            try:
                arrays = convert_joint_block(self.joints, block.names, values)
            except MessageError:
                return None
            if arrays is None:
                return SampleBlock("effort", stamps[:0], np.empty((0, len(self.profile.joints))))
            return SampleBlock("effort", stamps, arrays["effort"])
        assert isinstance(block, WrenchBlock)
        force = block.force.copy()
        bad = ~np.isfinite(force)
        if bad.any():
            self._wrench_nonfinite += int(bad.any(axis=1).sum())
            force[bad] = np.nan
        absurd = np.abs(force) > self._max_force  # NaN compares False
        if absurd.any():  # finite but implausible: dropped like a non-finite value
            self._wrench_implausible += int(absurd.any(axis=1).sum())
            force[absurd] = np.nan
        return SampleBlock("force", stamps, force)
