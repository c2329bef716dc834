"""The batch form of :class:`~ikt_ros.extract_stream.RecordStream`: joint states, wrenches and
audio decoded a run at a time (``ikt extract``'s default; ``--no-batch`` is the other).

Reading. An MCAP bag is read a chunk at a time by :func:`~ikt_ros.io.mcap_chunks.read_chunks`
(as the offline replay reads it, in rosbags' order); anything it does not take (sqlite3, ROS 1,
split, recovered) is read by rosbags and cut into chunks of ``max_run`` messages. Per chunk,
each joint-state, wrench and audio connection's messages are decoded at once with
:func:`~ikt_ros.io.batch_decode.decode_run`; joint states and wrenches are converted once with
the converters' rules applied to whole arrays (:func:`~ikt_ros.io.convert.convert_joint_block`;
NaN/Inf and implausible wrench values become NaN and are counted as before).

Handing on. The chunk is then handed on in windows of ``span_s`` log time (at most ``max_run``
messages): the window's other messages (events, audio info, anything the batch path does not
take) one by one in log-time order, slices of the converted blocks as
:class:`~ikt_ros.records.SampleBlock` s, which the segmenter treats exactly as their samples one
by one, and the window's audio, decoded in log-time order with the single messages (an AudioInfo
changes the decoder of the chunks after it), its PCM in one pass per block
(:meth:`~ikt_ros.io.audio.PcmDecoder.decode_many`) and its chunks as one
:class:`~ikt_ros.records.AudioRun` (one ``Segmenter.push_all``: the same decisions as one chunk
at a time). Records therefore reach the segmenter up to ``span_s`` out of stamp order, inside
its reorder window (``ikt extract`` keeps ``span_s`` at most half of it; the segmenter gives the
same trials for any such order, see :mod:`ikt_ros.segmentation`).

Whatever the batch path does not take goes the per-message way, with the same errors and counts:
ROS 1 bags, a type whose embedded definition is not the standard one, a message the batch
decoder hands back (:class:`~ikt_ros.io.batch_decode.Single`), and a run of messages that the
converters would reject (repeated joint names, an array longer than the names, a nanosec
field out of range), and audio that cannot be decoded in one pass (held before the first
AudioInfo, unstamped, bytes carried between chunks, MP3, or two audio connections in one chunk,
which share the decoder).
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import numpy.typing as npt

from ikt_ros import extract_stream
from ikt_ros.errors import DataLossError, MessageError
from ikt_ros.extract_stream import _PROGRESS_EVERY, AUDIO_INFO_WAIT_S, RecordStream
from ikt_ros.io.audio import PcmDecoder
from ikt_ros.io.batch_decode import AudioBlock, JointStateBlock, Single, WrenchBlock, decode_run
from ikt_ros.io.convert import NS_PER_S, convert_joint_block
from ikt_ros.io.mcap_chunks import Chunk, read_chunks
from ikt_ros.records import AudioRun, SampleBlock
from ikt_ros.segmentation import StreamItem

__all__ = ["BatchRecordStream"]

BATCHED = ("joint_states", "wrench")
"""Stream keys decoded in blocks (audio is decoded in blocks too, but kept per chunk)."""

_SINGLE, _BLOCK, _AUDIO = 0, 1, 2  # how a connection's messages are handled
Index = npt.NDArray[np.intp]


def _grouped(messages: Iterator[tuple[Any, int, bytes]], size: int) -> Iterator[Chunk]:
    """Consecutive messages as chunks of ``size`` (bags that are not read by MCAP chunks); a
    damaged bag's error after the chunk of the messages read before it."""
    chunk: Chunk = ([], [], [])
    try:
        for conn, t_log, raw in messages:
            chunk[0].append(conn)
            chunk[1].append(t_log)
            chunk[2].append(raw)
            if len(chunk[1]) >= size:
                yield chunk
                chunk = ([], [], [])
    except DataLossError:
        if chunk[1]:
            yield chunk
        raise
    if chunk[1]:
        yield chunk


class BatchRecordStream(RecordStream):
    """:class:`RecordStream` with joint states and wrenches in blocks (module docstring)."""

    span_s = 0.5
    """Log time a window may cover (s); ``ikt extract`` caps it at half the reorder window."""
    max_run = 2048
    """Messages a window holds at most."""

    def __iter__(self) -> Iterator[StreamItem]:
        bag, plan = self.bag, self.plan
        conns = [c for c in bag.select(plan.topics.values())
                 if c.msgtype in plan.types.get(self._keys[c.topic], (c.msgtype,))]
        self._handlers: dict[int, tuple[str, str, Any]] = {
            id(c): (c.topic, c.msgtype, getattr(self, f"_on_{self._keys[c.topic]}"))
            for c in conns}
        self._kinds = {id(c): (_BLOCK if self._keys[c.topic] in BATCHED
                               else _AUDIO if self._keys[c.topic] == "audio" else _SINGLE)
                       if bag.batch_decodable(c.msgtype) or self._keys[c.topic] not in
                       (*BATCHED, "audio") else _SINGLE for c in conns}
        self._templates: dict[int, list[Any]] = {}
        span_ns = round(self.span_s * NS_PER_S)
        unreported = 0
        chunks = read_chunks(bag, conns)
        source = chunks if chunks is not None else _grouped(bag.raw_messages(conns),
                                                            self.max_run)
        for chunk in source:
            n = len(chunk[1])
            self.messages += n
            unreported += n
            if unreported >= _PROGRESS_EVERY and self.progress is not None:
                self.progress(unreported)
                unreported = 0
            yield from self._chunk(*chunk, span_ns)
        yield from self._end_of_bag(unreported)

    def _chunk(self, conns: list[Any], times_l: list[int], raws: list[bytes],
               span_ns: int) -> Iterator[StreamItem]:
        """One chunk of messages (log-time order): each batched connection's messages decoded
        and converted at once, then handed on in windows of ``span_s`` log time: the window's
        single messages in order, then its slices of the blocks, then its audio."""
        n = len(times_l)
        times = np.asarray(times_l, dtype=np.int64)
        # the per-message path's cap, read where it reads it (a test lowers it there)
        cap = int(vars(extract_stream)["MAX_MESSAGE_BYTES"])
        number: dict[int, int] = {}
        firsts: list[Any] = []
        for conn in conns:  # a handful of connections: number them in one pass
            if id(conn) not in number:
                number[id(conn)] = len(firsts)
                firsts.append(conn)
        get = number.__getitem__
        codes = np.fromiter((get(id(c)) for c in conns), dtype=np.intp, count=n)
        big = np.fromiter(map(len, raws), dtype=np.int64, count=n) > cap
        lone = [np.flatnonzero(big)]  # positions handled message by message
        blocks: list[tuple[SampleBlock, Index]] = []
        audio: list[tuple[int, AudioBlock | None, Index]] = []  # (connection, block, positions)
        for k, conn in enumerate(firsts):
            where = np.flatnonzero((codes == k) & ~big) if len(firsts) > 1 or big.any() \
                else np.arange(n)
            kind = self._kinds[id(conn)]
            if kind == _SINGLE or not where.size:
                lone.append(where)
                continue
            positions = where.tolist()
            at = 0
            for block in decode_run(conn.msgtype, [raws[i] for i in positions],
                                    self._templates.setdefault(id(conn), [])):
                if isinstance(block, Single):
                    if kind == _AUDIO:
                        audio.append((id(conn), None, where[at:at + 1]))
                    else:
                        lone.append(where[at:at + 1])
                    at += 1
                    continue
                rows = where[at:at + block.n]
                at += block.n
                if isinstance(block, AudioBlock):
                    audio.append((id(conn), block, rows))
                    continue
                converted = self._convert(block)
                if converted is None:  # the converters reject these: each as they do
                    lone.append(rows)
                elif converted.stamps.size:
                    blocks.append((converted, rows))
        if len({key for key, _, _ in audio}) > 1:  # two audio connections share the decoder:
            lone += [rows for _, _, rows in audio]  # message by message, in log-time order
            audio = []
        singles = np.sort(np.concatenate(lone)) if len(lone) > 1 else lone[0]
        audio.sort(key=lambda piece: int(piece[2][0]))
        i = 0
        while i < n:
            j = max(min(int(np.searchsorted(times, times[i] + span_ns, side="right")),
                        i + self.max_run), i + 1)
            yield from self._window(i, j, conns, times, raws, singles, blocks, audio, cap)
            i = j

    def _window(self, i: int, j: int, conns: list[Any], times: npt.NDArray[np.int64],
                raws: list[bytes], singles: Index, blocks: list[tuple[SampleBlock, Index]],
                audio: list[tuple[int, AudioBlock | None, Index]],
                cap: int) -> Iterator[StreamItem]:
        """Messages ``i..j-1`` of a chunk (see :meth:`_chunk`). Audio is decoded in log-time
        order with the single messages (an AudioInfo between two chunks changes the decoder of
        the second); the blocks' samples go to the segmenter by stamp, in any order."""
        lo, hi = np.searchsorted(singles, (i, j)).tolist()
        done = i
        for p in singles[lo:hi].tolist():
            if audio:
                yield from self._audio_span(done, p, times, raws, audio)
                done = p
            conn, t_log, raw = conns[p], int(times[p]), raws[p]
            if len(raw) > cap:  # refused undecoded, as on the per-message path
                self.summary.failed_messages.add(
                    conn.topic, f"a message of {len(raw)} bytes, more than the {cap}-byte cap "
                    "(ikt_ros.limits.MAX_MESSAGE_BYTES); skipped undecoded")
                continue
            yield from self._out(self._single(self._handlers[id(conn)], t_log, raw))
            yield from self._check_held(t_log)
        for block, rows in blocks:
            a, b = np.searchsorted(rows, (i, j)).tolist()
            if b > a:
                part = block if (a, b) == (0, rows.size) else SampleBlock(
                    block.modality, block.stamps[a:b], block.values[a:b])
                yield from self._out(iter((part,)))
        if audio:
            yield from self._audio_span(done, j, times, raws, audio)
        yield from self._check_held(int(times[j - 1]))

    def _audio_span(self, i: int, j: int, times: npt.NDArray[np.int64], raws: list[bytes],
                    audio: list[tuple[int, AudioBlock | None, Index]]) -> Iterator[StreamItem]:
        """The audio messages at chunk positions ``i..j-1``, in order."""
        for key, ablock, rows in audio:
            if rows[-1] < i or rows[0] >= j:
                continue
            a, b = np.searchsorted(rows, (i, j)).tolist()
            if b <= a:
                continue
            handler = self._handlers[key]
            if ablock is None:
                p = int(rows[0])
                yield from self._out(self._single(handler, int(times[p]), raws[p]))
                continue
            index = rows[a:b].tolist()
            yield from self._out(self._audio(
                handler, ablock if (a, b) == (0, rows.size) else ablock.rows(a, b),
                [int(times[p]) for p in index], [raws[p] for p in index]))

    def _check_held(self, t_log: int) -> Iterator[StreamItem]:
        if self._held and self._held_since is not None and self._held_limit(t_log):
            yield from self._give_up_waiting(
                f"none arrived within {AUDIO_INFO_WAIT_S:g} s of the first audio")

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

    def _audio(self, handler: tuple[str, str, Any], block: AudioBlock, t_logs: list[int],
               raws: list[bytes]) -> Iterator[StreamItem]:
        """A decoded block of one connection's audio messages: PCM decoded in one pass where
        the per-message path would decode each chunk the same way
        (:meth:`~ikt_ros.io.audio.PcmDecoder.decode_many`), the chunks handed on as one
        :class:`~ikt_ros.records.AudioRun` (the segmenter still counts chunks)."""
        n = block.n
        decoder = self._decoder
        if (not block.stamped or self._held or self._audio_error
                or not isinstance(decoder, PcmDecoder)
                or np.any((block.nanosec < 0) | (block.nanosec >= NS_PER_S))):
            for i in range(n):
                yield from self._audio_one(handler, block, i, t_logs[i], raws[i])
            return
        stamps = block.t_ns
        frames = decoder.decode_many(np.stack(block.data), stamps) if n else []
        if frames is None:  # carried bytes or partial frames: each chunk by itself
            frames = []
            for i in range(n):
                try:
                    one = decoder.decode(block.data[i].tobytes(), int(stamps[i]))
                except MessageError as err:
                    self.summary.failed_messages.add(handler[0], str(err))
                    continue
                if one is not None:
                    frames.append(one)
        rate = int(decoder.format.rate_hz)
        clock = self._clock_audio
        for f in frames:
            clock(f.t_ns, len(f.samples), rate)
        if len(frames) == 1:
            yield frames[0]
        elif frames:
            yield AudioRun(tuple(frames))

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
