"""Batch CDR encoding of the simulator's hot types: arrays -> one serialised message per row.

::

    raws = encode_joint_states(t_ns, names, position, velocity, effort, typestore)  # list[bytes]
    raws = encode_wrenches(t_ns, frame_id, force, torque, typestore)
    raws = encode_audio(t_ns, pcm, chunk_bytes, typestore)                 # AudioDataStamped

The inverse of :mod:`ikt_ros.io.batch_decode` for a stretch of messages with one layout (the
same joint names, array lengths and frame id): the layout of little-endian CDR (encapsulation
``00 01 00 00``) is computed once, the first row is checked byte for byte against rosbags'
``serialize_cdr`` of the same message, and every row is then written into one ``(n, length)``
byte matrix (stamps and doubles at fixed offsets). Should the check ever fail (a typestore whose
definitions differ), every row is serialised by rosbags instead: the bytes are rosbags' either
way. Types: ``sensor_msgs/msg/JointState``, ``geometry_msgs/msg/WrenchStamped``,
``audio_common_msgs/msg/AudioDataStamped``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = ["encode_audio", "encode_joint_states", "encode_wrenches"]

_NS = 1_000_000_000
_HEAD = b"\x00\x01\x00\x00"  # CDR little endian; offsets below are relative to its end


def _align(p: int, n: int) -> int:
    return (p + n - 1) // n * n


class _Layout:
    """A CDR payload under construction: the template bytes and where the fields go."""

    def __init__(self) -> None:
        self.buf = bytearray()
        self.fields: dict[str, tuple[int, int]] = {}  # name -> (offset in the payload, count)

    def pad(self, n: int) -> None:
        self.buf += b"\x00" * (_align(len(self.buf), n) - len(self.buf))

    def uint32(self, value: int) -> None:
        self.pad(4)
        self.buf += int(value).to_bytes(4, "little")

    def string(self, text: str) -> None:
        data = text.encode("utf-8") + b"\x00"
        self.uint32(len(data))
        self.buf += data

    def header(self, frame_id: str) -> None:
        self.fields["stamp"] = (len(self.buf), 2)
        self.buf += b"\x00" * 8  # sec int32, nanosec uint32
        self.string(frame_id)

    def octets(self, name: str, n: int) -> None:
        """A ``uint8[]`` of ``n`` bytes (its count, then the bytes; no alignment)."""
        self.uint32(n)
        self.fields[name] = (len(self.buf), n)
        self.buf += b"\x00" * n

    def doubles(self, name: str, n: int, sequence: bool) -> None:
        if sequence:
            self.uint32(n)
        if n:
            self.pad(8)
        self.fields[name] = (len(self.buf), n)
        self.buf += b"\x00" * (8 * n)


def _fill(layout: _Layout, t_ns: npt.NDArray[np.int64],
          arrays: dict[str, npt.NDArray[Any]], dtype: str = "<f8") -> list[bytes]:
    """Every row's payload with its stamp and arrays (of ``dtype``: doubles, or bytes
    ``|u1``) written into the template."""
    n = t_ns.shape[0]
    size = len(_HEAD) + len(layout.buf)
    width = np.dtype(dtype).itemsize
    rows = np.empty((n, size), dtype=np.uint8)
    rows[:] = np.frombuffer(_HEAD + bytes(layout.buf), dtype=np.uint8)
    sec, nanosec = np.divmod(np.asarray(t_ns, dtype=np.int64), _NS)
    at = len(_HEAD) + layout.fields["stamp"][0]
    rows[:, at:at + 4] = sec.astype("<i4").view(np.uint8).reshape(n, 4)
    rows[:, at + 4:at + 8] = nanosec.astype("<u4").view(np.uint8).reshape(n, 4)
    for name, values in arrays.items():
        offset, count = layout.fields[name]
        if count:
            at = len(_HEAD) + offset
            block = np.ascontiguousarray(values, dtype=dtype).reshape(n, count)
            rows[:, at:at + width * count] = block.view(np.uint8).reshape(n, width * count)
    flat = rows.tobytes()
    return [flat[i * size:(i + 1) * size] for i in range(n)]


def _checked(raws: list[bytes], first: Any, msgtype: str, typestore: Any,
             each: Any) -> list[bytes]:
    """``raws`` if its first row is rosbags' bytes for ``first``, else rosbags for every row."""
    if not raws or bytes(typestore.serialize_cdr(first, msgtype)) == raws[0]:
        return raws
    return [bytes(typestore.serialize_cdr(each(i), msgtype)) for i in range(len(raws))]


def encode_joint_states(
    t_ns: npt.ArrayLike,
    names: Sequence[str],
    position: npt.ArrayLike,
    velocity: npt.ArrayLike,
    effort: npt.ArrayLike,
    typestore: Any,
    frame_id: str = "",
) -> list[bytes]:
    """``sensor_msgs/msg/JointState`` payloads: stamps ``t_ns`` ``(n,)`` int ns >= 0 and
    ``position``, ``velocity``, ``effort`` ``(n, J)`` float64 (``J = len(names)``)."""
    stamps = np.asarray(t_ns, dtype=np.int64)
    n, j = stamps.shape[0], len(names)
    arrays = {key: np.asarray(a, dtype=np.float64).reshape(n, j)
              for key, a in (("position", position), ("velocity", velocity), ("effort", effort))}
    layout = _Layout()
    layout.header(frame_id)
    layout.uint32(j)
    for name in names:
        layout.string(name)
    for key in ("position", "velocity", "effort"):
        layout.doubles(key, j, sequence=True)
    raws = _fill(layout, stamps, arrays)
    cls = typestore.types["sensor_msgs/msg/JointState"]
    header = typestore.types["std_msgs/msg/Header"]
    time = typestore.types["builtin_interfaces/msg/Time"]

    def message(i: int) -> Any:
        sec, nanosec = divmod(int(stamps[i]), _NS)
        return cls(header=header(stamp=time(sec=sec, nanosec=nanosec), frame_id=frame_id),
                   name=list(names), position=arrays["position"][i],
                   velocity=arrays["velocity"][i], effort=arrays["effort"][i])

    return _checked(raws, message(0) if n else None, "sensor_msgs/msg/JointState", typestore,
                    message)


def encode_wrenches(
    t_ns: npt.ArrayLike,
    frame_id: str,
    force: npt.ArrayLike,
    torque: npt.ArrayLike,
    typestore: Any,
) -> list[bytes]:
    """``geometry_msgs/msg/WrenchStamped`` payloads: stamps ``t_ns`` ``(n,)`` int ns >= 0,
    ``force`` (N) and ``torque`` (N m) ``(n, 3)`` float64 in frame ``frame_id``."""
    stamps = np.asarray(t_ns, dtype=np.int64)
    n = stamps.shape[0]
    arrays = {"force": np.asarray(force, dtype=np.float64).reshape(n, 3),
              "torque": np.asarray(torque, dtype=np.float64).reshape(n, 3)}
    layout = _Layout()
    layout.header(frame_id)
    layout.doubles("force", 3, sequence=False)
    layout.doubles("torque", 3, sequence=False)
    raws = _fill(layout, stamps, arrays)
    types = typestore.types
    vector = types["geometry_msgs/msg/Vector3"]

    def message(i: int) -> Any:
        sec, nanosec = divmod(int(stamps[i]), _NS)
        f, t = arrays["force"][i].tolist(), arrays["torque"][i].tolist()
        return types["geometry_msgs/msg/WrenchStamped"](
            header=types["std_msgs/msg/Header"](
                stamp=types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec),
                frame_id=frame_id),
            wrench=types["geometry_msgs/msg/Wrench"](
                force=vector(x=f[0], y=f[1], z=f[2]), torque=vector(x=t[0], y=t[1], z=t[2])))

    return _checked(raws, message(0) if n else None, "geometry_msgs/msg/WrenchStamped",
                    typestore, message)


def encode_audio(
    t_ns: npt.ArrayLike,
    pcm: bytes,
    chunk_bytes: int,
    typestore: Any,
    frame_id: str = "",
) -> list[bytes]:
    """``audio_common_msgs/msg/AudioDataStamped`` payloads of consecutive chunks of ``pcm``:
    message ``i`` carries ``pcm[i * chunk_bytes : (i + 1) * chunk_bytes]`` (the last may be
    shorter) and stamp ``t_ns[i]`` (``(n,)`` int ns >= 0, ``n = ceil(len(pcm) / chunk_bytes)``).

    The full-length chunks are written into one byte matrix; a shorter last chunk, and any
    chunk whose first full-length row does not match rosbags, is serialised by rosbags.
    """
    stamps = np.asarray(t_ns, dtype=np.int64)
    n = stamps.shape[0]
    if chunk_bytes < 1:
        raise ValueError(f"encode_audio: chunk_bytes must be >= 1, got {chunk_bytes}")
    if n != -(-len(pcm) // chunk_bytes):
        raise ValueError(f"encode_audio: {len(pcm)} bytes in chunks of {chunk_bytes} make "
                         f"{-(-len(pcm) // chunk_bytes)} messages, got {n} stamps")
    types = typestore.types
    data_cls = types["audio_common_msgs/msg/AudioData"]
    msgtype = "audio_common_msgs/msg/AudioDataStamped"

    def message(i: int) -> Any:
        sec, nanosec = divmod(int(stamps[i]), _NS)
        data = np.frombuffer(pcm[i * chunk_bytes:(i + 1) * chunk_bytes], dtype=np.uint8)
        return types[msgtype](
            header=types["std_msgs/msg/Header"](
                stamp=types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec),
                frame_id=frame_id),
            audio=data_cls(data=data))

    full = len(pcm) // chunk_bytes
    layout = _Layout()
    layout.header(frame_id)
    layout.octets("data", chunk_bytes)
    blocks = np.frombuffer(pcm, dtype=np.uint8, count=full * chunk_bytes)
    blocks = blocks.reshape(full, chunk_bytes)
    raws = _checked(_fill(layout, stamps[:full], {"data": blocks}, "|u1"),
                    message(0) if full else None, msgtype, typestore, message)
    if full < n:
        raws.append(bytes(typestore.serialize_cdr(message(full), msgtype)))
    return raws
