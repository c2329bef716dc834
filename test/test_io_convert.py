"""Message <-> record converters: duck typing, joint matching by name, malformed messages."""

from __future__ import annotations

import array
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from ikt_ros.errors import MessageError
from ikt_ros.io import convert
from ikt_ros.records import AudioFormat, BehaviorEventRecord, EventPhase, JointSample, WrenchSample

PROFILE = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint")
T = 1_700_000_000_123_456_789


def stamp(t_ns: int) -> SimpleNamespace:
    return SimpleNamespace(sec=t_ns // 10**9, nanosec=t_ns % 10**9)


def joint_state(names: list[str], effort: Any, position: Any = None, velocity: Any = None,
                t_ns: int = T) -> SimpleNamespace:
    """An rclpy-like JointState: array.array fields, plain attributes."""
    n = len(names)
    return SimpleNamespace(
        header=SimpleNamespace(stamp=stamp(t_ns), frame_id=""),
        name=names,
        position=array.array("d", position if position is not None else range(n)),
        velocity=array.array("d", velocity if velocity is not None else [0.0] * n),
        effort=array.array("d", effort),
    )


def test_reordered_joints_follow_the_profile() -> None:
    conv = convert.JointStateConverter(PROFILE)
    msg = joint_state(["elbow_joint", "shoulder_pan_joint", "shoulder_lift_joint"], [3, 1, 2])
    sample = conv(msg)
    assert sample is not None
    assert sample.t_ns == T
    np.testing.assert_array_equal(sample.effort, [1, 2, 3])
    np.testing.assert_array_equal(sample.position, [1, 2, 0])
    assert sample.effort.dtype == np.float64
    assert not conv.stats.missing


def test_missing_and_extra_joints() -> None:
    conv = convert.JointStateConverter(PROFILE)
    msg = joint_state(["gripper_joint", "elbow_joint", "shoulder_pan_joint"], [9, 3, 1])
    for _ in range(4):
        sample = conv(msg)
    assert sample is not None
    np.testing.assert_array_equal(sample.effort, [1, np.nan, 3])
    assert np.isnan(sample.position[1]) and np.isnan(sample.velocity[1])
    assert conv.stats.missing == {"shoulder_lift_joint": 4}
    assert "missing: shoulder_lift_joint x4" in conv.stats.summary()


def test_renamed_joints_need_aliases() -> None:
    names = ["ur5_shoulder_pan_joint", "ur5_shoulder_lift_joint", "ur5_elbow_joint"]
    msg = joint_state(names, [1, 2, 3])
    assert convert.JointStateConverter(PROFILE)(msg) is None  # none of the profile's joints
    plain = convert.joint_state_to_sample(msg, PROFILE)
    assert np.isnan(plain.effort).all()
    conv = convert.JointStateConverter(PROFILE, aliases={n: n[4:] for n in names})
    sample = conv(msg)
    assert sample is not None
    np.testing.assert_array_equal(sample.effort, [1, 2, 3])


def test_foreign_publisher_messages_are_skipped() -> None:
    conv = convert.JointStateConverter(PROFILE)
    assert conv(joint_state(["left_finger", "right_finger"], [0.1, 0.2])) is None
    assert conv(joint_state(list(PROFILE), [1, 2, 3])) is not None
    assert conv.stats.foreign == 1
    assert conv.stats.messages == 2


def test_empty_and_short_arrays_are_nan() -> None:
    conv = convert.JointStateConverter(PROFILE)
    empty = conv(joint_state(list(PROFILE), [], velocity=[]))
    assert empty is not None
    assert np.isnan(empty.effort).all() and np.isnan(empty.velocity).all()
    np.testing.assert_array_equal(empty.position, [0, 1, 2])
    short = conv(joint_state(["elbow_joint", "shoulder_pan_joint", "shoulder_lift_joint"],
                             [3.0]))
    assert short is not None
    np.testing.assert_array_equal(short.effort, [np.nan, np.nan, 3.0])
    assert conv.stats.short == {"effort": 2, "velocity": 1}


def test_nan_and_inf_become_nan() -> None:
    conv = convert.JointStateConverter(PROFILE)
    sample = conv(joint_state(list(PROFILE), [np.nan, np.inf, -np.inf]))
    assert sample is not None
    assert np.isnan(sample.effort).all()
    assert conv.stats.nonfinite == 3


def test_profile_order_fast_path_matches_the_general_path() -> None:
    """Names in the profile's order skip the gather: same values, own buffers, same counts."""
    effort = np.array([0.5, np.inf, -1.25])
    fast = convert.JointStateConverter(PROFILE)
    general = convert.JointStateConverter(PROFILE, aliases={"pan": "shoulder_pan_joint"})
    for names in (list(PROFILE), ["pan", *PROFILE[1:]]):
        conv = fast if names == list(PROFILE) else general
        msg = joint_state(names, effort)
        sample = conv(msg)
        assert sample is not None
        np.testing.assert_array_equal(sample.effort, [0.5, np.nan, -1.25])
        msg.effort[0] = 99.0  # the sample does not alias the message's buffer
        assert sample.effort[0] == 0.5
        assert conv.stats.nonfinite == 1
    short = fast(joint_state(list(PROFILE), [1.0]))  # shorter arrays leave the fast path
    assert short is not None and np.isnan(short.effort[1:]).all()


def test_fields_not_asked_for_are_not_converted() -> None:
    conv = convert.JointStateConverter(PROFILE, fields=("effort",))
    sample = conv(joint_state(list(PROFILE), [1.0, 2.0, 3.0], position=[np.inf, 0.0, 0.0]))
    assert sample is not None
    np.testing.assert_array_equal(sample.effort, [1.0, 2.0, 3.0])
    assert np.isnan(sample.position).all() and np.isnan(sample.velocity).all()
    assert not sample.position.flags.writeable  # shared: nobody may fill it in
    assert conv.stats.nonfinite == 0  # the position's Inf was never looked at
    with pytest.raises(MessageError, match="fields"):
        convert.JointStateConverter(PROFILE, fields=("torque",))


def test_malformed_joint_states() -> None:
    conv = convert.JointStateConverter(PROFILE)
    with pytest.raises(MessageError, match=r"JointState\.effort: 4 values for 3 names"):
        conv(joint_state(list(PROFILE), [1, 2, 3, 4]))
    with pytest.raises(MessageError, match="repeated: elbow_joint"):
        conv(joint_state(["elbow_joint", "elbow_joint"], [1, 2]))
    bad = joint_state(list(PROFILE), [1, 2, 3])
    bad.effort = ["a", "b", "c"]
    with pytest.raises(MessageError, match=r"JointState\.effort: expected a sequence of numbers"):
        conv(bad)
    no_names = SimpleNamespace(header=bad.header)
    with pytest.raises(MessageError, match="JointState: missing field 'name'"):
        conv(no_names)
    late = joint_state(list(PROFILE), [1, 2, 3])
    late.header.stamp.nanosec = 2 * 10**9
    with pytest.raises(MessageError, match="nanosec"):
        conv(late)
    with pytest.raises(MessageError, match="unique"):
        convert.JointStateConverter(["a", "a"])


def test_joint_state_round_trip_through_rosbags_classes() -> None:
    sample = JointSample(T, np.array([0.5, 1.5, 2.5]), np.zeros(3), np.array([-1.0, 0.0, 1.0]))
    msg = convert.joint_state_msg(sample, PROFILE, frame_id="base")
    assert msg.__msgtype__ == "sensor_msgs/msg/JointState"
    assert msg.header.frame_id == "base"
    back = convert.JointStateConverter(PROFILE)(msg)
    assert back is not None
    assert back.t_ns == T
    np.testing.assert_array_equal(back.position, sample.position)
    np.testing.assert_array_equal(back.effort, sample.effort)
    with pytest.raises(MessageError, match="2 values for 3 names"):
        convert.joint_state_msg(JointSample(T, np.zeros(2), np.zeros(3), np.zeros(3)), PROFILE)


class _RclpyLike:
    """Stands in for a generated rclpy class: keyword construction, array.array sequences."""

    name = ""

    def __init__(self, **fields: Any) -> None:
        self.__dict__.update(fields)

    @classmethod
    def get_fields_and_field_types(cls) -> dict[str, str]:
        return {}


def rclpy_lookup(name: str) -> type[Any]:
    return type(name.rsplit("/", 1)[1], (_RclpyLike,), {"name": name})


def test_constructors_use_the_lookup_and_rclpy_sequences() -> None:
    sample = JointSample(T, np.arange(3.0), np.zeros(3), np.ones(3))
    msg = convert.joint_state_msg(sample, PROFILE, lookup=rclpy_lookup)
    assert type(msg).name == "sensor_msgs/msg/JointState"
    assert isinstance(msg.effort, array.array) and msg.effort.typecode == "d"
    assert list(msg.position) == [0.0, 1.0, 2.0]
    assert msg.header.stamp.sec == T // 10**9 and msg.header.stamp.nanosec == T % 10**9
    audio = convert.audio_msg(b"\x01\x02\x03", T, lookup=rclpy_lookup)
    assert isinstance(audio.audio.data, array.array) and audio.audio.data.typecode == "B"
    assert convert.audio_payload(audio) == (T, b"\x01\x02\x03")
    back = convert.JointStateConverter(PROFILE)(msg)
    assert back is not None
    np.testing.assert_array_equal(back.effort, [1, 1, 1])


def test_wrench_both_ways() -> None:
    sample = WrenchSample(T, np.array([1.0, -2.0, 3.5]), np.array([0.1, 0.2, np.inf]))
    msg = convert.wrench_msg(sample, frame_id="tool0")
    assert msg.__msgtype__ == "geometry_msgs/msg/WrenchStamped"
    back = convert.wrench_to_sample(msg)
    assert back.t_ns == T
    np.testing.assert_array_equal(back.force, sample.force)
    np.testing.assert_array_equal(back.torque, [0.1, 0.2, np.nan])
    with pytest.raises(MessageError, match=r"WrenchStamped\.wrench\.force"):
        convert.wrench_to_sample(SimpleNamespace(
            header=SimpleNamespace(stamp=stamp(T)),
            wrench=SimpleNamespace(force=SimpleNamespace(x=1.0), torque=None)))
    with pytest.raises(MessageError, match="expected 3 values"):
        convert.wrench_msg(WrenchSample(T, np.zeros(2), np.zeros(3)))


def test_behavior_events_both_ways_and_phase_checked() -> None:
    record = BehaviorEventRecord(T, "ur5", "shake", "red-rice-50g", 4, EventPhase.ABORT)
    msg = convert.behavior_event_msg(record)
    assert msg.phase == msg.ABORT
    assert convert.behavior_event_to_record(msg) == record
    msg.phase = 7
    with pytest.raises(MessageError, match=r"BehaviorEvent\.phase: expected one of 0 \(START\)"):
        convert.behavior_event_to_record(msg)
    msg.phase = 0
    msg.behavior = ""
    with pytest.raises(MessageError, match=r"BehaviorEvent\.behavior"):
        convert.behavior_event_to_record(msg)


def test_audio_info_both_ways() -> None:
    fmt = AudioFormat(channels=2, rate_hz=44100, sample_format="S16LE", coding_format="wave",
                      bitrate=0)
    msg = convert.audio_info_msg(fmt)
    assert msg.__msgtype__ == "audio_common_msgs/msg/AudioInfo"
    assert convert.audio_format_from_msg(msg) == fmt
    with pytest.raises(MessageError, match="AudioInfo: missing field 'channels'"):
        convert.audio_format_from_msg(SimpleNamespace(sample_rate=1))


def test_audio_payload_variants() -> None:
    stamped = convert.audio_msg(bytes(range(10)), T)
    assert convert.audio_payload(stamped) == (T, bytes(range(10)))
    unstamped = SimpleNamespace(data=[1, 2, 3])
    assert convert.audio_payload(unstamped) == (None, b"\x01\x02\x03")
    with pytest.raises(MessageError, match="uint8"):
        convert.audio_payload(SimpleNamespace(data=[1000]))


def test_time_helpers() -> None:
    assert convert.stamp_to_ns(stamp(T)) == T
    assert convert.stamp_to_ns(convert.time_msg(-1)) == -1
    header = convert.header_msg(T, "map")
    assert convert.header_ns(SimpleNamespace(header=header)) == T
    with pytest.raises(MessageError, match="missing field 'header'"):
        convert.header_ns(SimpleNamespace())


def test_a_bad_stamp_reads_the_same_from_rosbags_and_rclpy_classes() -> None:
    rosbags_cls = convert.schemas.msg_class("sensor_msgs/msg/JointState")
    assert rosbags_cls.__name__ == "sensor_msgs__msg__JointState"
    rclpy_cls = type("JointState", (), {})  # rclpy's generated classes carry the short name
    bad = SimpleNamespace(stamp=SimpleNamespace(sec=1, nanosec=2 * 10**9))
    from_bag = rosbags_cls(header=bad, name=[], position=np.zeros(0), velocity=np.zeros(0),
                           effort=np.zeros(0))
    live = rclpy_cls()
    live.header = bad
    texts = []
    for msg in (from_bag, live):
        with pytest.raises(MessageError) as err:
            convert.header_ns(msg)
        texts.append(str(err.value))
    assert texts[0] == texts[1]
    assert texts[0].startswith("JointState.header.stamp.nanosec: expected")
