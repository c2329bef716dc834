"""The batch form of :class:`~ikt_ros.extract_stream.RecordStream`: joint states and wrenches
decoded and converted a run at a time (``ikt extract``'s default; ``--no-batch`` is the other).

The messages of the joint-state and wrench connections are collected for ``span_s`` of log time
(at most ``max_run`` of them), decoded with :func:`~ikt_ros.io.batch_decode.decode_run` and
converted with the converters' rules applied to whole arrays
(:func:`~ikt_ros.io.convert.convert_joint_block`; NaN/Inf wrench values become NaN and are
counted as before), and handed on as :class:`~ikt_ros.records.SampleBlock` s, which the
segmenter treats exactly as their samples one by one. Every other topic (events, audio info,
audio) is converted message by message as before, in log-time order; the blocks therefore reach
the segmenter up to ``span_s`` after the records around them, well inside its reorder window (it
gives the same trials for any such order, see :mod:`ikt_ros.segmentation`).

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

from ikt_ros.errors import DataLossError, MessageError
from ikt_ros.extract_stream import _PROGRESS_EVERY, AUDIO_INFO_WAIT_S, RecordStream
from ikt_ros.io.batch_decode import AudioBlock, JointStateBlock, Single, WrenchBlock, decode_run
from ikt_ros.io.convert import NS_PER_S, convert_joint_block
from ikt_ros.limits import MAX_MESSAGE_BYTES
from ikt_ros.records import SampleBlock
from ikt_ros.segmentation import StreamItem

__all__ = ["BatchRecordStream"]

BATCHED = ("joint_states", "wrench")
"""Stream keys decoded in runs."""


class BatchRecordStream(RecordStream):
    """:class:`RecordStream` with joint states and wrenches in blocks (module docstring)."""

    span_s = 0.2
    """Log time a run may cover (s); well below the reorder window (``ikt extract``: 1 s)."""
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
        run_start: int | None = None
        queued = 0
        span_ns = round(self.span_s * NS_PER_S)
        unreported = 0
        for conn, t_log, raw in bag.raw_messages(conns):
            self.messages += 1
            unreported += 1
            if unreported >= _PROGRESS_EVERY and self.progress is not None:
                self.progress(unreported)
                unreported = 0
            if len(raw) > MAX_MESSAGE_BYTES:  # as RecordStream: refused before decoding
                self.summary.failed_messages.add(
                    handlers[id(conn)][0], f"a message of {len(raw)} bytes, more than the "
                    f"{MAX_MESSAGE_BYTES}-byte cap (ikt_ros.limits.MAX_MESSAGE_BYTES); "
                    "skipped undecoded")
                continue
            if id(conn) in batched:
                if run_start is None:
                    run_start = t_log
                runs.setdefault(id(conn), []).append(raw)
                queued += 1
                if queued >= self.max_run or t_log - run_start > span_ns:
                    yield from self._out(self._flush(runs, handlers))
                    runs, run_start, queued = {}, None, 0
                continue
            if id(conn) in audio:
                yield from self._out(self._audio(handlers[id(conn)], id(conn), t_log, raw))
            else:
                yield from self._out(self._single(handlers[id(conn)], t_log, raw))
            if self._held and self._held_since is not None and self._held_limit(t_log):
                yield from self._give_up_waiting("none arrived within "
                                                 f"{AUDIO_INFO_WAIT_S:g} s of the first audio")
        yield from self._out(self._flush(runs, handlers))
        if self.progress is not None and unreported:
            self.progress(unreported)
        if self._held:
            yield from self._give_up_waiting("none arrived before the end of the bag")
        self._joint_notes()
        self._stream_notes()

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

    def _audio(self, handler: tuple[str, str, Any], key: int, t_log: int,
               raw: bytes | memoryview) -> Iterator[StreamItem]:
        """One audio message, decoded without rosbags where it can be; in order, as before."""
        blocks = decode_run(handler[1], [raw], self._templates.setdefault(key, []))
        block = blocks[0]
        if not isinstance(block, AudioBlock) or (
                block.stamped and not 0 <= int(block.nanosec[0]) < NS_PER_S):
            yield from self._single(handler, t_log, raw)
            return
        t_ns = int(block.t_ns[0]) if block.stamped else None
        try:
            yield from list(self._on_audio_payload(t_log, t_ns, block.data[0].tobytes()))
        except (DataLossError, MessageError) as err:
            self.summary.failed_messages.add(handler[0], str(err))

    def _flush(self, runs: dict[int, list[bytes]],
               handlers: dict[int, tuple[str, str, Any]]) -> Iterator[StreamItem]:
        for key, raws in runs.items():
            msgtype = handlers[key][1]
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
        absurd = np.abs(force) > self._max_force  # as RecordStream._on_wrench (NaN: False)
        if absurd.any():
            self._wrench_implausible += int(absurd.any(axis=1).sum())
            force[absurd] = np.nan
        return SampleBlock("force", stamps, force)
