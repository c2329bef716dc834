"""feature_extractor: sensor streams -> trials -> ``ikt_ros_msgs/TrialFeatures``.

Subscribes to the robot profile's topics (``robot_profile`` parameter: a profile name such as
``ur5`` or a YAML path):

==================  ========================================  ===============================
joint_states        sensor_msgs/JointState (effort)           sensor data QoS
wrench              geometry_msgs/WrenchStamped               sensor data QoS
audio               audio_common_msgs/AudioDataStamped        sensor data QoS
audio_info          audio_common_msgs/AudioInfo               reliable, volatile
events              ikt_ros_msgs/BehaviorEvent                reliable, volatile
end_of_stream_topic std_msgs/String (bag_replay's end marker) reliable, volatile
==================  ========================================  ===============================

AudioInfo and events are subscribed *volatile* by default: a volatile subscription matches both
volatile publishers (audio_common's ``audio_capture`` publishes AudioInfo reliable, volatile,
depth 1, every 5 s) and transient-local ones (bag_replay), a transient-local one only the
latter. Audio that arrives without AudioInfo for ``audio_info_timeout_s`` of its stamps makes
``/diagnostics`` WARN, naming the topic and ``audio_info_durability``. MP3 audio (AudioInfo
``coding_format`` mp3, or recognised by its bytes when no AudioInfo came) is decoded to PCM
(:mod:`ikt_ros.io.mp3`); where it cannot be, the audio is refused with the reason.

A message on ``end_of_stream_topic`` (bag_replay sends one after the last message of the bag)
runs :meth:`FeatureExtractor.flush`, so the last trial is published before a replay launch
shuts down; under rclpy ``flush()`` also runs when the node is interrupted (SIGINT).

Messages become records (:mod:`ikt_ros.io.convert`, :class:`~ikt_ros.io.audio.AudioDecoder`) and go
to a streaming :class:`~ikt_ros.segmentation.Segmenter`; when a trial ends its features are
extracted (:func:`~ikt_ros.features.extractor.extract_trial`) and published on
``features_topic`` (stamp = the trial's END). A timer moves the segmenter on when the streams go
quiet (sensor time estimated as the newest stamp plus the node-clock time since it arrived, so a
skew between the robot's and this machine's clocks does no harm).

Bad input never stops the node: a malformed message is counted per topic and cause and logged
(rate limited); a WrenchStamped with NaN/Inf force is dropped (``nonfinite``), so is one beyond the
profile's ``plausible.force`` (``implausible``; efforts beyond ``plausible.effort`` are
counted and become "no value", as in ``ikt extract``); audio before a
valid AudioInfo is dropped (``no_audio_info``) unless it is MP3; a rejected AudioInfo leaves
the previous format in force. A BehaviorEvent stamped ``time_jump_s`` before the newest stamp seen
(a looping replay) resets the segmenter. A trial whose sensor is constant (flat-lined) is
still published and counted. Counts are published on ``/diagnostics``, with the messages the
offline host dropped from a full subscription queue.

Parameters: ``robot_profile`` (ur5), ``features_topic`` (/ikt/trial_features), ``modalities``
("audio,effort,force"), ``reorder_window_s`` (0.5), ``max_gap_s`` (0.1), ``advance_period_s``
(0.1), ``sensor_queue_depth`` (50), ``audio_info_durability`` / ``events_durability``
("volatile", the default, or "transient_local"), ``audio_info_timeout_s`` (3.0),
``end_of_stream_topic`` (/ikt/end_of_stream), ``time_jump_s`` (5.0), ``diagnostics_period_s``
(1.0; wall clock). All are read at start-up: setting one later is refused (parameters of
rclpy's own, e.g. ``use_sim_time`` or QoS overrides, are left to rclpy).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from ikt_ros.config import RobotProfile, load_profile
from ikt_ros.errors import ConfigError, IktError, MessageError
from ikt_ros.features.extractor import extract_trial
from ikt_ros.io import convert
from ikt_ros.io.audio import AudioDecoder, PcmDecoder, decoder_for, sniff_decoder
from ikt_ros.io.batch_decode import AudioBlock, JointStateBlock, Rows
from ikt_ros.io.convert import NS_PER_S
from ikt_ros.records import MODALITIES, BehaviorEventRecord, SampleBlock, Trial
from ikt_ros.runtime.health import NodeHealth
from ikt_ros.runtime.interfaces import trial_features_msg
from ikt_ros.runtime.node import NodeBase
from ikt_ros.runtime.params import UNBOUNDED, ParamRange, declare_in_range
from ikt_ros.runtime.qos import durability, reliable, sensor_data
from ikt_ros.segmentation import Segmenter, StreamItem, flat_modalities

__all__ = ["PARAMETER_RANGES", "FeatureExtractor", "main"]

PARAMETER_RANGES: dict[str, ParamRange] = {
    "reorder_window_s": ParamRange(0.0, UNBOUNDED),
    "max_gap_s": ParamRange(1e-6, UNBOUNDED),
    "advance_period_s": ParamRange(1e-4, UNBOUNDED),
    "sensor_queue_depth": ParamRange(1, UNBOUNDED),
    "audio_info_timeout_s": ParamRange(0.0, UNBOUNDED),
    "time_jump_s": ParamRange(0.0, UNBOUNDED),
    "diagnostics_period_s": ParamRange(0.0, UNBOUNDED),
}
"""Bounds of the numeric parameters (a ``ParameterDescriptor`` range under rclpy); the
segmenter also wants ``time_jump_s`` > ``reorder_window_s``."""

_NS = 1_000_000_000
_KEPT_BLOCKS = 4
"""Converted blocks kept per topic (offline batches)."""


class _Stamp:
    """``builtin_interfaces/Time`` fields, to convert a block's rejected stamp the usual way."""

    def __init__(self, sec: int, nanosec: int) -> None:
        self.sec, self.nanosec = sec, nanosec


class _Converted:
    """A decoded joint-state or wrench block after the per-message rules, for all its rows.

    ``ok``: rows whose header stamp converts (the others are rejected when they arrive);
    ``stamps``, ``values``: the ok rows (``values`` None for joint states of another robot);
    ``error``: the MessageError every ok row gets (a malformed layout); ``counts``: the joint
    statistics per row; ``finite`` / ``dropped``: wrench rows without NaN/Inf force / whether
    any has some. Row ``i`` of the block is ok row ``okc[i]`` when ``ok[i]``.
    """

    def __init__(self, block: Any, node: FeatureExtractor) -> None:
        self.block = block
        ok = (block.nanosec >= 0) & (block.nanosec < _NS)
        self.all_ok = bool(ok.all())
        self.ok = ok
        self.okc: npt.NDArray[np.intp] | None = None
        if not self.all_ok:
            self.okc = np.zeros(ok.size + 1, dtype=np.intp)
            np.cumsum(ok, out=self.okc[1:])
        self.stamps = block.t_ns if self.all_ok else block.t_ns[ok]
        self.values: npt.NDArray[np.float64] | None = None
        self.error: MessageError | None = None
        self.counts: convert.JointBlockCounts | None = None
        self.finite: npt.NDArray[np.bool_] | None = None
        """Rows kept: finite and within the plausible bound (wrench blocks)."""
        self.implausible: npt.NDArray[np.bool_] | None = None
        self.dropped = False
        if isinstance(block, JointStateBlock):
            values = {"position": block.position, "velocity": block.velocity,
                      "effort": block.effort}
            if not self.all_ok:
                values = {k: v[ok] for k, v in values.items()}
            counts: list[convert.JointBlockCounts] = []
            try:
                arrays = convert.convert_joint_block(node.joints, block.names, values,
                                                     counts=counts)
            except MessageError as err:
                self.error = err
                return
            self.counts = counts[0]
            self.values = None if arrays is None else arrays["effort"]
        else:
            force = np.array(block.force if self.all_ok else block.force[ok], dtype=np.float64)
            bad = ~np.isfinite(force)
            if bad.any():
                force[bad] = np.nan
            nonfinite_rows = bad.any(axis=1)
            with np.errstate(invalid="ignore"):  # NaN compares False
                absurd = np.abs(force) > node.max_force
            implausible: npt.NDArray[np.bool_] = np.logical_and(absurd.any(axis=1),
                                                                ~nonfinite_rows)
            self.implausible = implausible
            finite = ~(nonfinite_rows | implausible)
            self.finite = finite
            self.dropped = not bool(finite.all())
            self.values = force

    def accept(self, node: FeatureExtractor, topic: str, where: str, start: int,
               stop: int) -> tuple[int, int]:
        """Count the arrival of rows ``start..stop-1`` (rejecting bad stamps); their ok rows."""
        node.health.received[topic] += stop - start - 1  # the guard counted the span once
        if self.all_ok:
            return start, stop
        assert self.okc is not None
        block = self.block
        for i in (start + np.flatnonzero(~self.ok[start:stop])).tolist():
            try:
                convert.stamp_to_ns(_Stamp(int(block.sec[i]), int(block.nanosec[i])),
                                    f"{where}.header.stamp")
            except MessageError as err:
                node.health.reject(topic, type(err).__name__, str(err))
        return int(self.okc[start]), int(self.okc[stop])


def parse_modalities(text: str) -> tuple[str, ...]:
    """``"audio,effort"`` -> ``("audio", "effort")``; :class:`ConfigError` for unknown names."""
    names = tuple(m.strip() for m in text.split(",") if m.strip())
    unknown = sorted(set(names) - set(MODALITIES))
    if unknown or not names:
        raise ConfigError(f"modalities {text!r}: expected a comma-separated subset of "
                          f"{', '.join(MODALITIES)}")
    return names


class FeatureExtractor(NodeBase):
    """Cuts the robot's sensor streams into trials and publishes their features."""

    NODE_NAME = "feature_extractor"

    def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self._startup_parameters: set[str] = set()
        """Parameters this node declared (read at start-up); others are rclpy's own."""
        param = self._declare
        self.profile: RobotProfile = load_profile(param("robot_profile", "ur5"))
        self.modalities = parse_modalities(param("modalities", ",".join(MODALITIES)))
        features_topic = param("features_topic", "/ikt/trial_features")
        window = param("reorder_window_s", 0.5)
        max_gap = param("max_gap_s", 0.1)
        advance = param("advance_period_s", 0.1)
        depth = param("sensor_queue_depth", 50)
        self.audio_info_durability = param("audio_info_durability", "volatile")
        info_qos = durability(self.audio_info_durability, 1)
        event_qos = durability(param("events_durability", "volatile"), 10)
        self.audio_info_timeout_ns = round(param("audio_info_timeout_s", 3.0) * _NS)
        end_topic = param("end_of_stream_topic", "/ikt/end_of_stream")
        self.time_jump_ns = round(param("time_jump_s", 5.0) * _NS)
        period = param("diagnostics_period_s", 1.0)

        self.segmenter = Segmenter.from_profile(self.profile, reorder_window_s=window,
                                                max_gap_s=max_gap,
                                                time_jump_s=self.time_jump_ns / _NS)
        # the profile's plausible bounds, as `ikt extract` applies them (issue 13, class 7)
        self.joints = convert.JointStateConverter(self.profile.joints, fields=("effort",),
                                                  max_abs=self.profile.plausible["effort"])
        self.max_force = float(self.profile.plausible["force"])
        self._blocks: dict[str, list[_Converted]] = {}  # per topic: blocks batches come from
        self._audio_checked: tuple[AudioBlock, list[int]] | None = None  # its bad stamps
        self.decoder: AudioDecoder | None = None
        self._no_info: tuple[int, int] | None = None  # stamps of the first, last audio w/o info
        self.config_hash = self.profile.features.config_hash()
        self._newest_ns: int | None = None
        self._newest_at_ns = 0

        self.health = NodeHealth(self, hardware_id=self.profile.name, period_s=period)
        self.health.sources.append(self._report)
        self.health.warnings.append(self._audio_info_warning)
        self._features_cls = self.get_message("ikt_ros_msgs/msg/TrialFeatures")
        self.publisher = self.create_publisher(self._features_cls, features_topic, reliable(10))
        topics = self.profile.topics
        subscriptions = [
            ("sensor_msgs/msg/JointState", topics.joint_states, self._on_joint_state,
             sensor_data(depth)),
            ("geometry_msgs/msg/WrenchStamped", topics.wrench, self._on_wrench,
             sensor_data(depth)),
            ("audio_common_msgs/msg/AudioDataStamped", topics.audio, self._on_audio,
             sensor_data(depth)),
            ("audio_common_msgs/msg/AudioInfo", topics.audio_info, self._on_audio_info,
             info_qos),
            ("ikt_ros_msgs/msg/BehaviorEvent", topics.events, self._on_event, event_qos),
            ("std_msgs/msg/String", end_topic, self._on_end_of_stream, reliable(10)),
        ]
        self.subscriptions_ = []
        batch_callbacks = {topics.joint_states: self._on_joint_block,
                           topics.wrench: self._on_wrench_block,
                           topics.audio: self._on_audio_block}
        for msgtype, topic, callback, qos in subscriptions:
            if not str(topic).strip():  # a stream the profile turns off ("")
                continue
            guarded = self.health.guard(topic, self._bind_topic(callback, topic))
            sub = self.create_subscription(self.get_message(msgtype), topic, guarded, qos)
            self.subscriptions_.append(sub)
            accept = getattr(sub, "accept_batches", None)  # offline host only
            if accept is not None and topic in batch_callbacks:
                accept(self.health.guard(topic, self._bind_topic(batch_callbacks[topic], topic)))
        self.timer = self.create_timer(advance, self.health.guard("timer:advance", self._advance))
        self.add_on_set_parameters_callback(self.health.guard_parameters(self._on_parameters))
        self.get_logger().info(
            f"feature_extractor for {self.profile.name}: {', '.join(self.modalities)} from "
            f"{topics.joint_states}, {topics.wrench}, {topics.audio}; events on {topics.events}; "
            f"features on {features_topic}")

    def _declare(self, name: str, default: Any) -> Any:
        self._startup_parameters.add(name)
        return declare_in_range(self, name, default, PARAMETER_RANGES)

    @staticmethod
    def _bind_topic(callback: Any, topic: str) -> Any:
        def on_message(msg: Any) -> None:
            callback(msg, topic)

        return on_message

    def _on_parameters(self, params: list[Any]) -> Any:
        """Validation phase: refuse changes to our read-at-start-up parameters only."""
        result = self.get_message("rcl_interfaces/msg/SetParametersResult")
        fixed = [p.name for p in params if p.name in self._startup_parameters]
        if fixed:
            return result(successful=False,
                          reason=f"{', '.join(fixed)}: read at start-up; restart the node")
        return result(successful=True, reason="")

    # -- callbacks -----------------------------------------------------------------------------

    def _on_joint_state(self, msg: Any, topic: str) -> None:
        sample = self.joints(msg)
        if sample is None:  # another publisher's joints (e.g. a gripper): not ours
            self.health.counters[f"ignored {topic} (no profile joint)"] += 1
            return
        self._push(sample)

    def _on_wrench(self, msg: Any, topic: str) -> None:
        sample = convert.wrench_to_sample(msg)
        if not np.all(np.isfinite(sample.force)):
            self.health.reject(topic, "nonfinite",
                               f"force {sample.force.tolist()} holds NaN/Inf; sample dropped")
            return
        if np.any(np.abs(sample.force) > self.max_force):
            self.health.reject(topic, "implausible", self._implausible_force(sample.force))
            return
        self._push(sample)

    def _implausible_force(self, force: Any) -> str:
        return (f"force {np.asarray(force).tolist()} beyond the plausible |f| <= "
                f"{self.max_force:g} N (profile plausible.force); sample dropped")

    def _on_audio_info(self, msg: Any, topic: str) -> None:
        fmt = convert.audio_format_from_msg(msg)
        first = self.decoder is None
        self.decoder = decoder_for(fmt, self.decoder)  # MessageError (counted) if unusable
        self._no_info = None
        if first:  # audio_capture re-sends its AudioInfo every 5 s: say it once
            self.get_logger().info(f"{topic}: {fmt.coding_format or 'PCM'}, {fmt.channels} "
                                   f"channel(s) {fmt.sample_format} at {fmt.rate_hz} Hz")

    def _on_audio(self, msg: Any, topic: str) -> None:
        t_ns, data = convert.audio_payload(msg)
        self._decode_audio(t_ns, data, topic)

    def _decode_audio(self, t_ns: int | None, data: bytes, topic: str,
                      out: list[StreamItem] | None = None) -> None:
        """One audio chunk (raw bytes, stamp or None) -> frames pushed (appended to ``out``
        when given), or a counted reject."""
        if self.decoder is None:
            self.decoder = sniff_decoder(data)  # MP3 needs no AudioInfo; MessageError if
            if self.decoder is not None:       # it cannot be decoded here
                self.get_logger().info(f"{topic}: MP3 audio (recognised by its frame "
                                       "headers), decoded to PCM")
        if self.decoder is None:
            t = t_ns if t_ns is not None else self.get_clock().now().nanoseconds
            self._no_info = (self._no_info[0] if self._no_info else t, t)
            self.health.reject(topic, "no_audio_info",
                               f"no valid AudioInfo received on {self.profile.topics.audio_info}"
                               " yet; audio dropped")
            return
        frames = self.decoder.decode(data, t_ns)
        if frames is None:
            return
        if out is not None:
            out.append(frames)
        else:
            self._push(frames)

    def _audio_info_warning(self) -> str | None:
        if self._no_info is None:
            return None
        waited = self._no_info[1] - self._no_info[0]
        if waited < self.audio_info_timeout_ns:
            return None
        topics = self.profile.topics
        hint = (" (audio_info_durability is transient_local: a volatile AudioInfo publisher "
                "such as audio_capture never matches it; set audio_info_durability:=volatile)"
                if self.audio_info_durability.strip().lower().startswith("transient")
                else " (is the AudioInfo publisher running, on that topic?)")
        return (f"audio on {topics.audio} for {waited / _NS:.1f} s without an AudioInfo on "
                f"{topics.audio_info}: dropped{hint}")

    def _on_end_of_stream(self, msg: Any, topic: str) -> None:
        self.health.counters["end-of-stream markers"] += 1
        self.get_logger().info(f"{topic}: end of stream ({getattr(msg, 'data', '')}): "
                               "flushing the segmenter")
        self.flush()

    def _on_event(self, msg: Any, topic: str) -> None:
        event = convert.behavior_event_to_record(msg)
        newest = self._newest_ns
        jumps = self.segmenter.report.time_jumps
        self._push(event)  # the segmenter detects a clock jump (time_jump_s) and restarts
        if self.segmenter.report.time_jumps != jumps:
            self._time_jump(event, newest)

    def _time_jump(self, event: BehaviorEventRecord, newest: int | None) -> None:
        back = (newest - event.t_ns) / 1e9 if newest is not None else 0.0
        self.get_logger().warning(
            f"time jumped back {back:.1f} s (a looping replay?): segmentation restarts")
        self.health.counters["time jumps"] += 1
        if self.decoder is not None:
            self.decoder.reset()
        self._newest_ns = event.t_ns
        self._newest_at_ns = self.get_clock().now().nanoseconds

    def _advance(self) -> None:
        if self._newest_ns is None:
            return
        now = self.get_clock().now().nanoseconds
        if self._newest_at_ns <= 0 or now < self._newest_at_ns:
            self._newest_at_ns = now  # the clock started (or jumped back): measure from here
            return
        estimate = self._newest_ns + now - self._newest_at_ns
        self._publish(self.segmenter.advance_to(estimate))

    # -- batches (offline host): the callbacks above applied to a block at once -------------------
    # A batch is a span of a decoded block (batch_decode.Rows). The block is checked and
    # converted once, the first time a span of it arrives (_Converted); each span then costs a
    # few slices. Statistics and rejections are counted per span, when its messages arrive.

    def _converted(self, part: Any, topic: str) -> tuple[_Converted, int, int]:
        """The conversion of ``part``'s block (cached) and the span's rows in it."""
        rows = part if isinstance(part, Rows) else Rows(part, 0, part.n)
        recent = self._blocks.setdefault(topic, [])
        cached = next((c for c in recent if c.block is rows.block), None)
        if cached is None:  # a few kept: two connections of one topic interleave their blocks
            cached = _Converted(rows.block, self)
            recent.append(cached)
            if len(recent) > _KEPT_BLOCKS:
                recent.pop(0)
        return cached, rows.start, rows.stop

    def _on_joint_block(self, part: Any, topic: str) -> None:
        conv, start, stop = self._converted(part, topic)
        lo, hi = conv.accept(self, topic, "JointState", start, stop)
        if hi == lo:
            return
        if conv.error is not None:
            for _ in range(hi - lo):
                self.health.reject(topic, type(conv.error).__name__, str(conv.error))
            return
        assert conv.counts is not None
        conv.counts.add_to(self.joints.stats, lo, hi)
        if conv.values is None:
            self.health.counters[f"ignored {topic} (no profile joint)"] += hi - lo
            return
        self._push(SampleBlock("effort", conv.stamps[lo:hi], conv.values[lo:hi]))

    def _on_wrench_block(self, part: Any, topic: str) -> None:
        conv, start, stop = self._converted(part, topic)
        lo, hi = conv.accept(self, topic, "WrenchStamped", start, stop)
        if hi == lo:
            return
        assert conv.values is not None and conv.finite is not None
        if conv.dropped:  # rows with NaN/Inf force: rejected, as _on_wrench does
            finite = conv.finite[lo:hi]
            assert conv.implausible is not None
            for i in (lo + np.flatnonzero(~finite)).tolist():
                if conv.implausible[i]:
                    self.health.reject(topic, "implausible",
                                       self._implausible_force(conv.values[i]))
                else:
                    self.health.reject(topic, "nonfinite", f"force {conv.values[i].tolist()} "
                                       "holds NaN/Inf; sample dropped")
            if not finite.all():
                stamps, values = conv.stamps[lo:hi][finite], conv.values[lo:hi][finite]
                if stamps.size:
                    self._push(SampleBlock("force", stamps, values))
                return
        self._push(SampleBlock("force", conv.stamps[lo:hi], conv.values[lo:hi]))

    def _on_audio_block(self, part: Any, topic: str) -> None:
        rows = part if isinstance(part, Rows) else Rows(part, 0, part.n)
        block = rows.block
        assert isinstance(block, AudioBlock)
        self.health.received[topic] += rows.n - 1  # the guard counted the span once
        frames: list[StreamItem] = []
        decoder, lo, hi = self.decoder, rows.start, rows.stop
        if (block.stamped and isinstance(decoder, PcmDecoder) and hi > lo
                and not self._bad_stamps(block, lo, hi)):
            # every row is a valid stamp and PCM: one pass for the span (what decoding each
            # row gives, io/audio.py decode_many), else row by row below
            data = block.matrix[lo:hi] if block.matrix is not None else np.stack(
                block.data[lo:hi])
            many = decoder.decode_many(data, block.sec[lo:hi] * _NS + block.nanosec[lo:hi])
            if many is not None:
                if many:
                    self._push_all(list(many))
                return
        for i in range(rows.start, rows.stop):
            sec, nanosec = int(block.sec[i]), int(block.nanosec[i])
            try:  # a row is handled exactly as _on_audio handles one message
                t_ns = (convert.stamp_to_ns(_Stamp(sec, nanosec), "AudioDataStamped.header.stamp")
                        if block.stamped else None)
                self._decode_audio(t_ns, block.data[i].tobytes(), topic, frames)
            except IktError as err:
                self.health.reject(topic, type(err).__name__, str(err))
        if frames:  # decoding does not depend on the segmenter: push them together
            self._push_all(frames)

    def _bad_stamps(self, block: AudioBlock, lo: int, hi: int) -> bool:
        """Whether a row ``lo..hi-1`` of ``block`` has a nanosec field out of range (the
        block's rows checked once, when its first span arrives)."""
        if self._audio_checked is None or self._audio_checked[0] is not block:
            bad = (block.nanosec < 0) | (block.nanosec >= NS_PER_S)
            count = np.zeros(bad.size + 1, dtype=np.intp)
            np.cumsum(bad, out=count[1:])
            self._audio_checked = (block, count.tolist())
        count_at = self._audio_checked[1]
        return bool(count_at[hi] - count_at[lo])

    # -- trials --------------------------------------------------------------------------------

    def _push(self, item: StreamItem) -> None:
        t_ns = int(item.stamps[-1]) if isinstance(item, SampleBlock) else int(item.t_ns)
        if self._newest_ns is None or t_ns > self._newest_ns:
            self._newest_ns = t_ns
            self._newest_at_ns = self.get_clock().now().nanoseconds
        self._publish(self.segmenter.push(item))

    def _push_all(self, items: list[StreamItem]) -> None:
        """:meth:`_push` on each of ``items`` (records, not blocks), in one segmenter call."""
        newest = max(int(item.t_ns) for item in items)
        if self._newest_ns is None or newest > self._newest_ns:
            self._newest_ns = newest
            self._newest_at_ns = self.get_clock().now().nanoseconds
        self._publish(self.segmenter.push_all(items))

    def flush(self) -> None:
        """End of stream (bag end, shutdown): emit what the segmenter still holds."""
        self._publish(self.segmenter.finish())
        self._newest_ns = None

    def _publish(self, trials: list[Trial]) -> None:
        for trial in trials:
            result = extract_trial(trial, self.profile.features, modalities=self.modalities)
            for modality, reason in result.skipped.items():
                self.health.counters[f"skipped {modality}"] += 1
                self.get_logger().debug(f"trial {trial.behavior}/{trial.trial}: no {modality} "
                                        f"features ({reason})")
            if not result.features.features:
                self.health.counters["trials without features"] += 1
                continue
            for modality in flat_modalities(trial):
                if modality in result.features.features:
                    self.health.counters[f"flat-lined {modality} (constant in a trial)"] += 1
            msg = trial_features_msg(result.features, self.profile.features,
                                     lookup=self.get_message, config_hash=self.config_hash)
            self.publisher.publish(msg)
            self.health.counters["trials published"] += 1

    def _report(self) -> list[tuple[str, object]]:
        out: list[tuple[str, object]] = [
            (f"segmentation {k}", v) for k, v in sorted(self.segmenter.report.summary().items())]
        stats = self.joints.stats
        out += [(f"joint states missing {j}", n) for j, n in sorted(stats.missing.items())]
        out += [(f"joint states short {f}", n) for f, n in sorted(stats.short.items())]
        if stats.nonfinite:
            out.append(("joint states NaN/Inf values", stats.nonfinite))
        if stats.implausible:
            out.append((f"joint states implausible values (|effort| > {stats.max_abs:g})",
                        stats.implausible))
        return out


def main(args: list[str] | None = None) -> None:
    """``ros2 run ikt_ros feature_extractor``."""
    from ikt_ros.runtime.rclpy_host import spin

    spin(FeatureExtractor, args)
