"""Write rosbag2 bags (MCAP or sqlite3, CDR, message definitions embedded).

::

    with BagWriter(tmp / "bag", storage="mcap") as bag:       # or storage="sqlite3"
        bag.add_topic("/joint_states", "sensor_msgs/msg/JointState", qos="sensor_data")
        bag.write("/joint_states", t_ns, msg)                 # msg: a typestore message object
    write_bag(path, [(topic, msgtype, t_ns, msg), ...], storage="mcap")

- ``msg`` objects come from :func:`ikt_ros.io.schemas.msg_class` (or the constructors of
  :mod:`ikt_ros.io.convert`); ``t_ns`` is the log time (int ns). Messages may be written in any
  order: readers return them in log-time order.
- ``qos`` is a :data:`QOS_PRESETS` key (``default``, ``sensor_data``, ``latched``) or a sequence
  of rosbags ``Qos`` profiles, recorded as the topic's offered QoS (``ros2 bag play`` uses it).
- On an exception inside the ``with`` block the partial bag directory is removed.
- Errors: :class:`BagError` (path exists, unknown type or topic, I/O), :class:`MessageError` (a
  message of the wrong type, or one that does not serialise, naming the topic).

Also available from :mod:`ikt_ros.io.bags`.
"""

from __future__ import annotations

import functools
import os
import shutil
from collections import Counter
from collections.abc import Iterable, Sequence
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import numpy.typing as npt
from rosbags.interfaces import (
    Connection,
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

from ikt_ros.errors import BagError, MessageError, error_reason
from ikt_ros.io import schemas
from ikt_ros.io.mcap_write import append_block

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

PathLike = str | os.PathLike[str]


_MAX_TIME = QosTime(9223372036, 854775807)  # "infinite", as rosbag2 records it
QOS_PRESETS: dict[str, Qos] = {
    "default": Qos(QosHistory.KEEP_LAST, 10, QosReliability.RELIABLE, QosDurability.VOLATILE,
                   _MAX_TIME, _MAX_TIME, QosLiveliness.AUTOMATIC, _MAX_TIME, False),
    "sensor_data": Qos(QosHistory.KEEP_LAST, 5, QosReliability.BEST_EFFORT,
                       QosDurability.VOLATILE, _MAX_TIME, _MAX_TIME, QosLiveliness.AUTOMATIC,
                       _MAX_TIME, False),
    "latched": Qos(QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE,
                   QosDurability.TRANSIENT_LOCAL, _MAX_TIME, _MAX_TIME, QosLiveliness.AUTOMATIC,
                   _MAX_TIME, False),
}
"""Offered QoS written with a topic: ROS 2 defaults, ``rclpy.qos.qos_profile_sensor_data``,
and a latched (transient-local, depth 1) profile for ``AudioInfo``-like topics."""

Storage = Literal["mcap", "sqlite3"]
Compression = Literal["none", "zstd"]

_CHUNK_COMPRESSION: dict[str, CompressionFormat | None] = {
    "none": None, "zstd": CompressionFormat.ZSTD,
}

_MCAP_CHUNK_BYTES = 2**20
"""rosbags' McapWriter closes a chunk once it holds more than this (storage_mcap.py, write)."""


_FAST_MCAP_ROSBAGS = frozenset({"0.11.9"})
"""rosbags versions whose ``Writer.write`` + ``McapWriter.write`` :meth:`BagWriter.write_many`
reproduces (test_bag_writer_many.py checks the bytes); any other goes message by message."""


@functools.lru_cache(maxsize=1)
def _rosbags_version() -> str | None:
    """The installed rosbags' version (read once: ``importlib.metadata`` parses the package's
    metadata on every call, about 2 ms, once per :meth:`BagWriter.write_many`)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("rosbags")
    except PackageNotFoundError:  # pragma: no cover - rosbags installed without metadata
        return None


def _fast_mcap(writer: Writer, storage: Any) -> bool:
    """Whether :meth:`BagWriter.write_many` may append to ``storage``'s chunk itself: rosbags'
    MCAP writer (storage-side or no compression) of a version it was checked against."""
    try:
        from rosbags.rosbag2.storage_mcap import McapWriter
    except ImportError:  # pragma: no cover - another rosbags layout
        return False
    if _rosbags_version() not in _FAST_MCAP_ROSBAGS:
        return False
    if type(storage) is not McapWriter or writer.compression_mode == CompressionMode.MESSAGE:
        return False
    chunk = getattr(storage, "chunk", None)
    return (all(hasattr(chunk, a) for a in ("message_start_time", "message_end_time", "bio",
                                            "msgs"))
            and all(hasattr(storage, a) for a in ("message_start_time", "message_end_time",
                                                  "channel_stats", "close_chunk", "compressor",
                                                  "compression", "bio", "chunks"))
            and isinstance(getattr(writer, "counts", None), dict)
            and hasattr(writer, "min_timestamp") and hasattr(writer, "max_timestamp"))


class BagWriter:
    """Write a rosbag2 bag (CDR, definitions embedded) from typestore message objects.

    ``path`` is the bag directory to create (must not exist); ``storage`` is ``"mcap"`` or
    ``"sqlite3"``; ``typestore`` defaults to :func:`ikt_ros.io.schemas.typestore`.
    ``compression``: ``"zstd"`` compresses MCAP chunks (storage-side: every MCAP
    reader decompresses them itself, ``metadata.yaml`` records no compression; a simulated
    session shrinks about 2.3 times with zstd). sqlite3 bags are never compressed (rosbag2's
    sqlite3 storage has only per-message or whole-file compression, both poor for small
    messages), so asking for it there is a :class:`BagError`.
    """

    def __init__(
        self, path: PathLike, storage: Storage = "mcap", *, typestore: Typestore | None = None,
        compression: Compression = "none",
    ) -> None:
        plugins = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
        if storage not in plugins:
            raise BagError(f"{path}: storage {storage!r} is not 'mcap' or 'sqlite3'")
        if compression not in _CHUNK_COMPRESSION:
            raise BagError(f"{path}: compression {compression!r} is not one of "
                           f"{', '.join(_CHUNK_COMPRESSION)}")
        if compression != "none" and storage != "mcap":
            raise BagError(f"{path}: compression {compression!r} needs storage 'mcap'")
        self.path = Path(path)
        self.storage = storage
        self.compression = compression
        self.typestore = typestore or schemas.typestore()
        self._plugin = plugins[storage]
        self._writer: Writer | None = None
        self._conns: dict[str, Connection] = {}
        self.counts: Counter[str] = Counter()
        """Messages written per topic."""

    def __enter__(self) -> BagWriter:
        self.open()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    def open(self) -> None:
        """Create the bag directory; :class:`BagError` if ``path`` exists."""
        if self.path.exists():
            raise BagError(f"{self.path}: exists already; not overwriting")
        try:
            self._writer = Writer(self.path, version=Writer.VERSION_LATEST,
                                  storage_plugin=self._plugin)
            chunk_format = _CHUNK_COMPRESSION[self.compression]
            if chunk_format is not None:
                self._writer.set_compression(CompressionMode.STORAGE, chunk_format)
            self._writer.open()
        except Exception as err:  # WriterError, OSError, sqlite3.Error
            self._writer = None
            raise BagError(f"{self.path}: cannot create bag: {error_reason(err)}") from err

    def add_topic(self, topic: str, msgtype: str, qos: str | Sequence[Qos] | None = None) -> None:
        """Declare ``topic`` of ``msgtype``; ``qos``: a :data:`QOS_PRESETS` key or Qos profiles."""
        writer = self._open_writer()
        if topic in self._conns:
            raise BagError(f"{self.path}: topic {topic} added twice")
        if msgtype not in self.typestore.fielddefs:
            raise BagError(f"{self.path}: topic {topic}: unknown message type {msgtype!r}")
        if qos is None or isinstance(qos, str):
            key = qos or "default"
            if key not in QOS_PRESETS:
                raise BagError(f"{self.path}: topic {topic}: QoS preset {key!r} is not one of "
                               f"{', '.join(QOS_PRESETS)}")
            profiles: Sequence[Qos] = [QOS_PRESETS[key]]
        else:
            profiles = list(qos)
        try:
            self._conns[topic] = writer.add_connection(
                topic, msgtype, typestore=self.typestore, offered_qos_profiles=profiles
            )
        except Exception as err:  # WriterError, TypesysError
            raise BagError(f"{self.path}: topic {topic}: {error_reason(err)}") from err

    @property
    def topics(self) -> dict[str, str]:
        """Topics added so far -> their message type."""
        return {topic: conn.msgtype for topic, conn in self._conns.items()}

    def write(self, topic: str, t_ns: int, msg: Any) -> None:
        """Serialise ``msg`` (CDR) and write it on ``topic`` at log time ``t_ns`` (int ns >= 0)."""
        writer = self._open_writer()
        data = self.serialize(topic, msg)
        if t_ns < 0:
            raise BagError(f"{self.path}: topic {topic}: log time {t_ns} ns is negative")
        writer.write(self._conns[topic], int(t_ns), data)
        self.counts[topic] += 1

    def serialize(self, topic: str, msg: Any) -> bytes:
        """The CDR bytes of ``msg`` for ``topic`` (checked against the topic's type), as
        :meth:`write` would write them (for :meth:`write_many`)."""
        conn = self._conns.get(topic)
        if conn is None:
            raise BagError(f"{self.path}: topic {topic} was not added (call add_topic first)")
        have = getattr(msg, "__msgtype__", conn.msgtype)
        if have != conn.msgtype:
            raise MessageError(f"{self.path}: topic {topic} has type {conn.msgtype}, "
                               f"got a {have} message")
        try:
            return bytes(self.typestore.serialize_cdr(msg, conn.msgtype))
        except Exception as err:  # SerdeError, struct.error, AttributeError, ...
            raise MessageError(f"{self.path}: topic {topic}: cannot serialise the "
                               f"{conn.msgtype} message: {error_reason(err)}") from err

    def write_many(self, items: Iterable[tuple[str, int, bytes]]) -> None:
        """Write serialised payloads ``(topic, t_ns, data)`` in the given order: the same bag,
        byte for byte, as :meth:`write_raw` on each (the bytes are not checked here).

        MCAP: the message records go straight into rosbags' pending chunk, as its
        ``McapWriter.write`` puts them there, built and indexed by numpy
        (:mod:`ikt_ros.io.mcap_write`), without the per-message calls (about 5 us a message;
        a simulated source session has 2 million); errors (an unknown topic, a negative stamp)
        are raised before anything is written. Any other storage, or a rosbags
        whose writer does not look as expected, goes through :meth:`write_raw`.
        """
        rows = list(items)
        if not rows:
            return
        topics, stamps, payloads = (list(column) for column in zip(*rows, strict=True))
        names = list(dict.fromkeys(topics))
        place = {topic: i for i, topic in enumerate(names)}
        self.write_block(names, np.fromiter((place[t] for t in topics), dtype=np.int64,
                                            count=len(topics)), stamps, payloads)

    def write_block(self, topics: Sequence[str], index: npt.ArrayLike, t_ns: npt.ArrayLike,
                    payloads: Sequence[bytes]) -> None:
        """:meth:`write_many` for messages given as columns: message ``i`` is ``payloads[i]``
        on ``topics[index[i]]`` at log time ``t_ns[i]`` (``index``, ``t_ns``: ``(n,)`` ints);
        the same bag, byte for byte, as :meth:`write_raw` on each, without a tuple per
        message (the simulator's bag writer: about 300 000 messages per minute simulated)."""
        writer = self._open_writer()
        which = np.asarray(index, dtype=np.int64).reshape(-1)
        stamps = np.asarray(t_ns, dtype=np.int64).reshape(-1)
        if not which.size == stamps.size == len(payloads):
            raise BagError(f"{self.path}: write_block: {which.size} topic indexes, "
                           f"{stamps.size} stamps and {len(payloads)} payloads")
        if which.size == 0:
            return
        if which.min() < 0 or which.max() >= len(topics):
            raise BagError(f"{self.path}: write_block: topic index out of range 0.."
                           f"{len(topics) - 1}")
        for topic in topics:
            if topic not in self._conns:
                raise BagError(f"{self.path}: topic {topic} was not added (call add_topic "
                               "first)")
        if stamps.min() < 0:
            i = int(np.argmax(stamps < 0))
            raise BagError(f"{self.path}: topic {topics[which[i]]}: log time {stamps[i]} ns "
                           "is negative")
        storage = getattr(writer, "storage", None)
        if not _fast_mcap(writer, storage):
            for k, t, data in zip(which.tolist(), stamps.tolist(), payloads, strict=True):
                self.write_raw(topics[k], t, data)
            return
        assert storage is not None
        ids = np.array([self._conns[topic].id for topic in topics], dtype=np.int64)
        # the records go into rosbags' pending chunk, and full chunks are closed, as
        # McapWriter.write would do it message by message (mcap_write: its bytes)
        append_block(storage, ids[which], stamps, list(payloads), _MCAP_CHUNK_BYTES)
        writer.min_timestamp = min(writer.min_timestamp, int(stamps.min()))
        writer.max_timestamp = max(writer.max_timestamp, int(stamps.max()))
        for k, n in enumerate(np.bincount(which, minlength=len(topics)).tolist()):
            if n:
                storage.channel_stats[int(ids[k])] += n
                writer.counts[int(ids[k])] += n
                self.counts[topics[k]] += n

    def write_raw(self, topic: str, t_ns: int, data: bytes) -> None:
        """Write an already serialised CDR payload of ``topic``'s type at log time ``t_ns``
        (:mod:`ikt_ros.io.batch_encode`; the bytes are not checked here)."""
        writer = self._open_writer()
        conn = self._conns.get(topic)
        if conn is None:
            raise BagError(f"{self.path}: topic {topic} was not added (call add_topic first)")
        if t_ns < 0:
            raise BagError(f"{self.path}: topic {topic}: log time {t_ns} ns is negative")
        writer.write(conn, int(t_ns), data)
        self.counts[topic] += 1

    def close(self) -> None:
        """Finish the bag (index, ``metadata.yaml``)."""
        writer, self._writer = self._writer, None
        if writer is None:
            return
        try:
            writer.close()
        except Exception as err:  # WriterError, OSError, sqlite3.Error
            raise BagError(f"{self.path}: cannot finish bag: {error_reason(err)}") from err

    def abort(self) -> None:
        """Give up: close the storage and remove the partial bag directory."""
        writer, self._writer = self._writer, None
        if writer is None:
            return
        try:
            writer.abort()
        finally:
            shutil.rmtree(self.path, ignore_errors=True)

    def _open_writer(self) -> Writer:
        if self._writer is None:
            raise BagError(f"{self.path}: the bag writer is not open")
        return self._writer


def write_bag(
    path: PathLike,
    messages: Iterable[tuple[str, str, int, Any]],
    *,
    storage: Storage = "mcap",
    qos: dict[str, str] | None = None,
    typestore: Typestore | None = None,
) -> Path:
    """Write ``(topic, msgtype, t_ns, msg)`` tuples to a new bag; topics added on first use.

    ``qos`` maps topic -> :data:`QOS_PRESETS` key (default ``"default"``). Returns the bag path.
    """
    qos = qos or {}
    with BagWriter(path, storage, typestore=typestore) as bag:
        for topic, msgtype, t_ns, msg in messages:
            if topic not in bag.topics:
                bag.add_topic(topic, msgtype, qos.get(topic))
            bag.write(topic, t_ns, msg)
    return Path(path)
