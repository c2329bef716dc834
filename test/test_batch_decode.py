"""Batch CDR decoding (ikt_ros/io/batch_decode.py) equals rosbags' deserialiser per message."""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from ikt_ros.errors import DataLossError
from ikt_ros.io import convert, schemas
from ikt_ros.io.bags import BagReader
from ikt_ros.io.batch_decode import (
    AUDIO_DATA,
    AUDIO_DATA_STAMPED,
    BATCH_TYPES,
    JOINT_STATE,
    WRENCH_STAMPED,
    AudioBlock,
    JointStateBlock,
    Single,
    WrenchBlock,
    decode_run,
    standard_layout,
)

STORE = schemas.typestore()
T0 = 1_700_000_000_123_456_789


def cls(name: str) -> Any:
    return schemas.msg_class(name)


def joint_state(t_ns: int, names: list[str], pos: list[float], vel: list[float],
                eff: list[float], frame: str = "") -> Any:
    return cls(JOINT_STATE)(
        header=convert.header_msg(t_ns, frame), name=names,
        position=np.asarray(pos, dtype=np.float64), velocity=np.asarray(vel, dtype=np.float64),
        effort=np.asarray(eff, dtype=np.float64))


def wrench(t_ns: int, values: list[float], frame: str = "ft") -> Any:
    vec = cls("geometry_msgs/msg/Vector3")
    return cls(WRENCH_STAMPED)(
        header=convert.header_msg(t_ns, frame),
        wrench=cls("geometry_msgs/msg/Wrench")(force=vec(*values[:3]), torque=vec(*values[3:])))


def audio(t_ns: int, data: bytes, frame: str = "mic", stamped: bool = True) -> Any:
    inner = cls(AUDIO_DATA)(data=np.frombuffer(data, dtype=np.uint8))
    if not stamped:
        return inner
    return cls(AUDIO_DATA_STAMPED)(header=convert.header_msg(t_ns, frame), audio=inner)


def rows(blocks: list[Any], msgtype: str) -> list[dict[str, Any]]:
    """Per-message fields of decoded blocks (singles deserialised with rosbags)."""
    out: list[dict[str, Any]] = []
    for block in blocks:
        if isinstance(block, Single):
            out.append(fields(STORE.deserialize_cdr(block.raw, msgtype), msgtype) | {"single": 1})
            continue
        for i in range(block.n):
            row: dict[str, Any] = {"sec": int(block.sec[i]), "nanosec": int(block.nanosec[i]),
                                   "frame_id": block.frame_id}
            if isinstance(block, JointStateBlock):
                row |= {"name": list(block.names), "position": block.position[i],
                        "velocity": block.velocity[i], "effort": block.effort[i]}
            elif isinstance(block, WrenchBlock):
                row |= {"force": block.force[i], "torque": block.torque[i]}
            else:
                assert isinstance(block, AudioBlock)
                row |= {"data": block.data[i]}
                if not block.stamped:
                    row = {"data": block.data[i]}
            out.append(row)
    return out


def fields(msg: Any, msgtype: str) -> dict[str, Any]:
    """The same fields read from a rosbags message."""
    row: dict[str, Any] = {}
    if msgtype != AUDIO_DATA:
        row = {"sec": int(msg.header.stamp.sec), "nanosec": int(msg.header.stamp.nanosec),
               "frame_id": msg.header.frame_id}
    if msgtype == JOINT_STATE:
        row |= {"name": list(msg.name), "position": msg.position, "velocity": msg.velocity,
                "effort": msg.effort}
    elif msgtype == WRENCH_STAMPED:
        w = msg.wrench
        row |= {"force": np.array([w.force.x, w.force.y, w.force.z]),
                "torque": np.array([w.torque.x, w.torque.y, w.torque.z])}
    elif msgtype == AUDIO_DATA_STAMPED:
        row |= {"data": msg.audio.data}
    else:
        row |= {"data": msg.data}
    return row


def assert_same(raws: list[bytes], msgtype: str) -> list[Any]:
    """Batch decode ``raws``; every message equals rosbags' (NaN == NaN, bitwise)."""
    blocks = decode_run(msgtype, raws)
    got = rows(blocks, msgtype)
    assert len(got) == len(raws)
    for i, (row, raw) in enumerate(zip(got, raws, strict=True)):
        row.pop("single", None)
        want = fields(STORE.deserialize_cdr(raw, msgtype), msgtype)
        assert row.keys() == want.keys(), i
        for key, value in want.items():
            if isinstance(value, np.ndarray):
                np.testing.assert_array_equal(np.asarray(row[key]).view(np.uint8),
                                              np.ascontiguousarray(value).view(np.uint8),
                                              err_msg=f"message {i} {key}")
                assert np.asarray(row[key]).dtype == value.dtype
            else:
                assert row[key] == value, (i, key)
    return blocks


def ser(msg: Any, msgtype: str, little: bool = True) -> bytes:
    return bytes(STORE.serialize_cdr(msg, msgtype, little_endian=little))


@pytest.mark.parametrize("little", [True, False])
def test_joint_states_odd_shapes(little: bool) -> None:
    rng = np.random.default_rng(0)
    six = [f"joint_{i}" for i in range(6)]
    msgs = [joint_state(T0 + i * 8_000_000, six, rng.normal(size=6).tolist(),
                        rng.normal(size=6).tolist(), rng.normal(size=6).tolist())
            for i in range(20)]
    msgs += [
        joint_state(T0 + 1, six, [], [], []),                       # all arrays empty
        joint_state(T0 + 2, six, [], [], rng.normal(size=6).tolist()),  # effort only
        joint_state(T0 + 3, ["a", "bb", "ccc"], [1.0], [2.0, 3.0], [4.0, 5.0, 6.0]),  # short
        joint_state(T0 + 4, [], [], [], []),                       # no joints at all
        joint_state(T0 + 5, ["é", "x" * 33], [np.nan, np.inf], [-np.inf, 0.0], [1.0, 2.0],
                    frame="base_link"),                           # UTF-8, non-finite values
        joint_state(-5_000_000_000, six, [0.0] * 6, [0.0] * 6, [0.0] * 6),  # negative sec
    ]
    msgs += [joint_state(T0 + 10 + i, six, [], [], [float(i)] * 6, frame="f" * (i % 5))
             for i in range(12)]
    raws = [ser(m, JOINT_STATE, little) for m in msgs]
    blocks = assert_same(raws, JOINT_STATE)
    assert not any(isinstance(b, Single) for b in blocks)
    assert isinstance(blocks[0], JointStateBlock) and blocks[0].n == 20
    assert blocks[0].t_ns[0] == T0


def test_interleaved_layouts_and_long_runs() -> None:
    """Two publishers on one topic (same length, other names), then one long run: each message
    goes with its own layout; a run is cut exactly where the layout changes."""
    rng = np.random.default_rng(1)
    arm, hand = [f"joint_{i}" for i in range(6)], [f"finger{i}" for i in range(6)]
    msgs = [joint_state(T0 + i, arm if i % 3 else hand, [], [], rng.normal(size=6).tolist())
            for i in range(40)]
    msgs += [joint_state(T0 + 100 + i, arm, [], [], rng.normal(size=6).tolist())
             for i in range(300)]  # longer than the first windows: the run is one block
    msgs.append(joint_state(T0 + 500, arm, [], [], [1.0] * 5))  # same names, other length
    raws = [ser(m, JOINT_STATE) for m in msgs]
    templates: list[Any] = []
    blocks = decode_run(JOINT_STATE, raws, templates)
    assert_same(raws, JOINT_STATE)
    sizes = [b.n for b in blocks]
    assert sum(sizes) == len(raws) and sizes[:3] == [1, 2, 1] and sizes[-2:] == [300, 1]
    assert len(templates) == 3


@pytest.mark.parametrize("little", [True, False])
def test_wrench_and_audio(little: bool) -> None:
    rng = np.random.default_rng(1)
    wr = [wrench(T0 + i, rng.normal(size=6).tolist(), frame="ft" * (i // 7)) for i in range(30)]
    wr.append(wrench(T0 + 99, [np.nan, np.inf, 1.0, 2.0, 3.0, 4.0], frame=""))
    blocks = assert_same([ser(m, WRENCH_STAMPED, little) for m in wr], WRENCH_STAMPED)
    assert [b.n for b in blocks if isinstance(b, WrenchBlock)][:1] == [7]
    for stamped, msgtype in ((True, AUDIO_DATA_STAMPED), (False, AUDIO_DATA)):
        sizes = [0, 1, 2, 3, 4, 5, 640, 640, 640, 641, 7, 0]
        au = [audio(T0 + i, rng.integers(0, 256, n).astype(np.uint8).tobytes(),
                    stamped=stamped) for i, n in enumerate(sizes)]
        blocks = assert_same([ser(m, msgtype, little) for m in au], msgtype)
        assert not any(isinstance(b, Single) for b in blocks)
        assert max(b.n for b in blocks) == 3  # the three 640-byte chunks share one block


def test_malformed_fall_back_to_rosbags() -> None:
    six = [f"j{i}" for i in range(6)]
    good = ser(joint_state(T0, six, [1.0] * 6, [], [2.0] * 6), JOINT_STATE)
    xcdr2 = b"\x00\x07" + good[2:]
    trailing = good + b"\x00" * 8
    no_nul = bytearray(good)
    no_nul[16 + 4 + 2] = ord("x")  # first joint name "j0\0": its terminator (frame "" takes 8)
    bad_utf8 = bytearray(good)
    bad_utf8[16 + 4] = 0xFF
    truncated = good[:40]
    raws = [good, xcdr2, good, trailing, bytes(no_nul), bytes(bad_utf8), truncated, good]
    blocks = decode_run(JOINT_STATE, raws)
    kinds = [type(b).__name__ for b in blocks]
    assert kinds == ["JointStateBlock", "Single", "JointStateBlock", "Single", "Single",
                     "Single", "Single", "JointStateBlock"]
    for block in blocks:  # what falls back is exactly what rosbags rejects
        if isinstance(block, Single):
            with pytest.raises(Exception):  # noqa: B017 - rosbags raises several kinds
                STORE.deserialize_cdr(block.raw, JOINT_STATE)
    # a velocity count that differs from the template's (same total length) is re-parsed
    a = ser(joint_state(T0, ["a", "b"], [1.0, 2.0], [3.0, 4.0], [5.0]), JOINT_STATE)
    b = ser(joint_state(T0, ["a", "b"], [1.0, 2.0], [3.0], [4.0, 5.0]), JOINT_STATE)
    assert len(a) == len(b)
    assert_same([a, a, b, a], JOINT_STATE)
    assert decode_run("std_msgs/msg/String", [good]) == [Single(good)]


def test_standard_layout_only() -> None:
    for msgtype in BATCH_TYPES:
        assert standard_layout(STORE, msgtype)
    assert not standard_layout(STORE, "std_msgs/msg/String")
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    custom = get_typestore(Stores.EMPTY)
    custom.register(get_types_from_msg("float64[] effort\nstring[] name", JOINT_STATE))
    assert not standard_layout(custom, JOINT_STATE)


VERIFIED = {"bags": 0, "messages": 0}
"""What :func:`verify_open` checked in this session (IKT_VERIFY_BATCH_DECODE, conftest.py)."""


def verify_open(bag: BagReader) -> int:
    """Check every batch-type message of an open bag; returns how many were checked.

    Messages rosbags cannot deserialise are skipped (they fall back by construction), and a
    damaged bag is checked as far as it reads.
    """
    checked = 0
    for conn in bag.select():
        if conn.msgtype not in BATCH_TYPES or not bag.batch_decodable(conn.msgtype):
            continue
        raws: list[bytes] = []
        with contextlib.suppress(DataLossError):  # a damaged bag: what reads before the damage
            for _, _, raw in bag.raw_messages([conn]):
                raws.append(bytes(raw))
        good = []
        for raw in raws:
            try:
                STORE.deserialize_cdr(raw, conn.msgtype)
            except Exception:  # noqa: BLE001 - rosbags refuses it: so must the batch path
                assert decode_run(conn.msgtype, [raw]) == [Single(raw)]
                continue
            good.append(raw)
        assert_same(good, conn.msgtype)
        checked += len(good)
    VERIFIED["bags"] += 1
    VERIFIED["messages"] += checked
    return checked


def verify_bag(path: Path) -> int:
    """:func:`verify_open` on the bag at ``path``."""
    with BagReader(path) as bag:
        return verify_open(bag)


def test_simulated_session_bags(tmp_path: Path) -> None:
    """The simulated bags (what the demo, bench and node tests replay), both storages."""
    from ikt_ros.config import load_profile
    from ikt_ros.sim.bag import write_bag
    from ikt_ros.sim.session import simulate

    total = 0
    for robot, storage in (("ur5", "mcap"), ("baxter", "sqlite3")):
        path = tmp_path / f"{robot}-{storage}"
        write_bag(path, load_profile(robot),
                  simulate(robot, ["red-rice-50g", "blue-beans-300g"], ("shake", "drop"), 1, 3),
                  storage=storage)
        total += verify_bag(path)
    assert total > 1000
