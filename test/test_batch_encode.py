"""ikt_ros.io.batch_encode: the simulator's batch CDR encoder gives rosbags' bytes."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from ikt_ros.io import schemas
from ikt_ros.io.batch_encode import encode_audio, encode_joint_states, encode_wrenches

STORE = schemas.typestore()
T = STORE.types


def _header(t_ns: int, frame: str) -> Any:
    sec, nanosec = divmod(t_ns, 10**9)
    return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=sec,
                                                                           nanosec=nanosec),
                                    frame_id=frame)


@pytest.mark.parametrize("names", [["a"], ["shoulder_pan_joint", "x", "\u00e9lbow", "wr"], []])
@pytest.mark.parametrize("frame", ["", "ft", "tool0_frame"])
def test_joint_states_equal_rosbags_serialisation(names: list[str], frame: str) -> None:
    rng = np.random.default_rng(len(names) + len(frame))
    n, j = 7, len(names)
    t_ns = 1_700_000_000 * 10**9 + np.sort(rng.integers(0, 5 * 10**9, n))
    t_ns[0] = 0  # the epoch itself
    pos, vel, eff = (rng.normal(size=(n, j)) for _ in range(3))
    eff[n // 2, :] = np.nan if j else eff[n // 2, :]
    raws = encode_joint_states(t_ns, names, pos, vel, eff, STORE, frame_id=frame)
    assert len(raws) == n
    for i in range(n):
        msg = T["sensor_msgs/msg/JointState"](header=_header(int(t_ns[i]), frame), name=names,
                                              position=pos[i], velocity=vel[i], effort=eff[i])
        assert raws[i] == bytes(STORE.serialize_cdr(msg, "sensor_msgs/msg/JointState"))


@pytest.mark.parametrize("frame", ["", "f", "gripper_ft_frame"])
def test_wrenches_equal_rosbags_serialisation(frame: str) -> None:
    rng = np.random.default_rng(len(frame))
    n = 5
    t_ns = 1_700_000_000 * 10**9 + np.arange(n) * 8_000_000
    force, torque = rng.normal(size=(n, 3)) * 20, rng.normal(size=(n, 3))
    force[2, 1] = np.inf
    raws = encode_wrenches(t_ns, frame, force, torque, STORE)
    v = T["geometry_msgs/msg/Vector3"]
    for i in range(n):
        msg = T["geometry_msgs/msg/WrenchStamped"](
            header=_header(int(t_ns[i]), frame),
            wrench=T["geometry_msgs/msg/Wrench"](force=v(x=force[i, 0], y=force[i, 1],
                                                         z=force[i, 2]),
                                                 torque=v(x=torque[i, 0], y=torque[i, 1],
                                                          z=torque[i, 2])))
        assert raws[i] == bytes(STORE.serialize_cdr(msg, "geometry_msgs/msg/WrenchStamped"))
    assert encode_wrenches(t_ns[:0], frame, force[:0], torque[:0], STORE) == []


class _OtherLayout:
    """A typestore whose JointState serialises differently (e.g. another definition)."""

    types = T

    @staticmethod
    def serialize_cdr(msg: Any, msgtype: str) -> bytes:
        return b"other" + bytes(STORE.serialize_cdr(msg, msgtype))


def test_a_typestore_that_disagrees_gets_its_own_serialisation_for_every_row() -> None:
    t_ns = np.array([10**9, 2 * 10**9])
    raws = encode_joint_states(t_ns, ["a", "b"], np.ones((2, 2)), np.zeros((2, 2)),
                               np.full((2, 2), 3.0), _OtherLayout())
    assert all(r.startswith(b"other") for r in raws) and raws[0] != raws[1]


@pytest.mark.parametrize(("n_bytes", "chunk", "frame"),
                         [(1280 * 4, 1280, ""), (1280 * 4 + 6, 1280, ""), (7, 1280, "mic"),
                          (33, 3, "x"), (1, 1, "")])
def test_audio_equals_rosbags_serialisation(n_bytes: int, chunk: int, frame: str) -> None:
    rng = np.random.default_rng(n_bytes)
    pcm = rng.integers(0, 256, n_bytes, dtype=np.uint8).tobytes()
    n = -(-n_bytes // chunk)
    t_ns = 1_700_000_000 * 10**9 + 123 + np.arange(n) * 40_000_000
    raws = encode_audio(t_ns, pcm, chunk, STORE, frame)
    assert len(raws) == n
    kind = "audio_common_msgs/msg/AudioDataStamped"
    for i in range(n):
        data = np.frombuffer(pcm[i * chunk:(i + 1) * chunk], dtype=np.uint8)
        msg = T[kind](header=_header(int(t_ns[i]), frame),
                      audio=T["audio_common_msgs/msg/AudioData"](data=data))
        assert raws[i] == bytes(STORE.serialize_cdr(msg, kind))


def test_audio_checks_its_stamps_and_chunk() -> None:
    assert encode_audio(np.zeros(0, dtype=np.int64), b"", 4, STORE) == []
    with pytest.raises(ValueError, match="make 2 messages, got 3 stamps"):
        encode_audio(np.arange(3), b"12345", 4, STORE)
    with pytest.raises(ValueError, match="chunk_bytes must be >= 1"):
        encode_audio(np.arange(1), b"1", 0, STORE)
