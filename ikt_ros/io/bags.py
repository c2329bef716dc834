"""Read and write bags: rosbag2 directories, bare ``.mcap`` / ``.db3`` files, ROS 1 ``.bag``.

Reading (rosbags' rosbag1 / rosbag2 readers underneath; not ``AnyReader``, which renames service
types ``pkg/srv/X_Request`` and falls back to a default typestore only when *no* topic carries
a definition -- see :func:`ikt_ros.io.schemas.bag_typestore`)::

    with BagReader("run1/") as bag:        # or run1.mcap, run1.db3, run1.bag
        bag.topics                           # {topic: TopicInfo(topic, msgtype, count, known)}
        for m in bag.messages(["/joint_states"]):  # BagMessage(topic, msgtype, t_ns, msg)
            ...
    for m in read_messages("run1.bag", ["/wrist_right_ft"]):   # opens and closes for you
        ...

- The format is told from the file's first bytes, not its name (a renamed file still reads).
  A rosbag2 directory whose ``metadata.yaml`` is missing is read from the storage files in it,
  in split order (``run_2`` before ``run_10``), with a warning.
- Messages come in log-time order (``t_ns`` = the time the recorder logged the message, integer
  ns; header stamps are in ``msg.header.stamp``). A rosbag2 directory split into several files is
  read file after file, as the recorder wrote them.
- Topic filters match with or without the leading ``/`` (ROS 1 bags often hold relative names).
  A filter that matches no topic yields nothing: check :attr:`BagReader.topics`.
- Types are taken from the definitions embedded in the bag; topics without one fall back to
  :func:`ikt_ros.io.schemas.typestore` (ROS 1: :func:`~ikt_ros.io.schemas.ros1_typestore`), so
  ``ikt_ros_msgs`` and ``audio_common_msgs`` always resolve. A topic whose type is in neither is
  ``known=False``; selecting it raises :class:`BagError` unless ``on_error="skip"``.
- Everything that cannot be read raises :class:`BagError` naming the file and the reason; damage
  met part-way raises :class:`DataLossError` saying how many messages were read. With
  ``on_error="skip"`` undecodable messages are counted in :attr:`BagReader.undecodable` instead.
- A damaged file -- a truncated MCAP (recording killed, no footer), an MCAP chunk that does not
  decompress, a ROS 1 bag without a readable index, a truncated or corrupt sqlite3 file --
  raises :class:`DataLossError` saying so. ``BagReader(path, recover=True)`` reads every storage
  file with the recovering readers instead (:mod:`ikt_ros.io.recovery`: the intact chunks and
  rows, in log-time order) and lists each damaged place with the messages it cost in
  :attr:`BagReader.losses` (:attr:`BagReader.lost_messages` in all).
- A topic recorded with two types has both in ``TopicInfo.types``; messages keep their own
  type. Empty embedded definitions fall back to the built-in type (a warning), and ROS 1
  definitions that use the legacy ``roslib/Header`` read as ``std_msgs/Header``. Messages
  recorded, without a definition, before ``object_id`` was appended to ``BehaviorEvent`` /
  ``TrialFeatures`` decode with the older layout (:func:`~ikt_ros.io.schemas.legacy_typestore`).

Writing: :class:`BagWriter` and :func:`write_bag` live in :mod:`ikt_ros.io.bag_writer` and are
re-exported here::

    with BagWriter(tmp / "bag", storage="mcap") as bag:       # or storage="sqlite3"
        bag.add_topic("/joint_states", "sensor_msgs/msg/JointState", qos="sensor_data")
        bag.write("/joint_states", t_ns, msg)                 # msg: a typestore message object
    write_bag(path, [(topic, msgtype, t_ns, msg), ...], storage="mcap")
"""

from __future__ import annotations

import heapq
import re
import tempfile
from collections import Counter
from collections.abc import Iterable, Iterator, Sequence
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any, Literal, NamedTuple

from rosbags.interfaces import Connection
from rosbags.rosbag1 import Reader as Reader1
from rosbags.rosbag2 import Reader as Reader2

from ikt_ros.errors import BagError, DataLossError, IktError, error_reason
from ikt_ros.files import check_regular, open_regular
from ikt_ros.io import schemas
from ikt_ros.io.bag_writer import QOS_PRESETS, BagWriter, PathLike, Storage, write_bag
from ikt_ros.io.db3_recovery import Db3Recovery
from ikt_ros.io.mcap_recovery import McapRecovery
from ikt_ros.io.recovery import RecoveredFile
from ikt_ros.io.ros1_recovery import Ros1Recovery

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

__all__ = [
    "QOS_PRESETS",
    "BagMessage",
    "BagReader",
    "BagWriter",
    "PathLike",
    "Storage",
    "TopicInfo",
    "detect_format",
    "read_messages",
    "write_bag",
]

OnError = Literal["raise", "skip"]

MCAP_MAGIC = b"\x89MCAP0\r\n"
SQLITE_MAGIC = b"SQLite format 3\x00"
ROS1_MAGIC = b"#ROSBAG V2.0\n"
_SUFFIX = {"mcap": ".mcap", "db3": ".db3", "rosbag1": ".bag"}


class BagMessage(NamedTuple):
    """One deserialised message: topic, normalised type name, log time (int ns), message."""

    topic: str
    msgtype: str
    t_ns: int
    msg: Any


@dataclass(frozen=True)
class TopicInfo:
    """A topic of a bag: its type, how many messages it holds, and whether the type is known.

    ``types``: ``(type, count)`` per type recorded on the topic, in the order first seen; more
    than one when a topic was recorded with two types (``msgtype`` is then the first).
    """

    topic: str
    msgtype: str
    count: int
    known: bool
    types: tuple[tuple[str, int], ...] = ()


def detect_format(path: Path) -> str:
    """The kind of bag at ``path``, told from its first bytes.

    ``'rosbag2'`` (a directory), ``'mcap'``, ``'db3'`` or ``'rosbag1'``; else :class:`BagError`.
    """
    if path.is_dir():
        return "rosbag2"
    if not path.exists():
        raise BagError(f"{path}: no such file or directory")
    try:
        with open_regular(path, error=BagError, what="bag file") as handle:
            head = handle.read(16)
    except OSError as err:
        raise BagError(f"{path}: cannot read ({err.strerror})") from err
    if not head:
        raise BagError(f"{path}: not a bag (the file is empty)")
    if head.startswith(MCAP_MAGIC):
        return "mcap"
    if head.startswith(SQLITE_MAGIC):
        return "db3"
    if head.startswith(ROS1_MAGIC):
        return "rosbag1"
    if head.startswith(b"#ROSBAG V"):
        version = head[9:12].decode(errors="replace")
        raise BagError(f"{path}: ROS 1 bag format {version} is not supported (only 2.0)")
    raise BagError(f"{path}: not a bag (neither rosbag2, MCAP, sqlite3 nor ROS 1 bag data)")


class BagReader:
    """An open bag of any supported format; use as a context manager (see the module docstring)."""

    def __init__(self, path: PathLike, *, recover: bool = False) -> None:
        self.path = Path(path)
        self.recover = recover
        self.format = ""
        """``'rosbag2-mcap'``, ``'rosbag2-sqlite3'``, ``'mcap'``, ``'db3'`` or ``'rosbag1'``."""
        self.recovered = False
        """True when the bag was read with the recovering readers (``recover=True``)."""
        self.losses: list[str] = []
        """One line per damaged place found with ``recover=True``: where, why, messages lost."""
        self.lost_messages = 0
        """Messages lost (exact counts plus estimates) in the damaged places."""
        self.undecodable: Counter[str] = Counter()
        """Messages per topic that could not be deserialised (``on_error="skip"``)."""
        self._stack: ExitStack | None = None
        self._readers: list[Reader1 | Reader2] = []
        self.warnings: list[str] = []
        """Non-fatal findings, e.g. a type hash that differs from its embedded definition."""
        self._recovered: list[RecoveredFile] = []
        self._conns: list[Connection] = []
        self._store: Typestore = schemas.typestore()
        self._is2 = True

    # -- opening -------------------------------------------------------------------------------

    def __enter__(self) -> BagReader:
        self.open()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def open(self) -> None:
        """Open the bag; raises :class:`BagError` naming the file and the reason."""
        if self._stack is not None:
            raise BagError(f"{self.path}: already open")
        self._stack = ExitStack()
        try:
            self._open()
        except IktError:
            self.close()
            raise
        except Exception as err:  # a damaged file that trips a parser in an unforeseen way
            self.close()
            raise BagError(f"{self.path}: cannot read the bag: {error_reason(err)} "
                           f"({type(err).__name__})") from err
        except BaseException:
            self.close()
            raise

    def _open(self) -> None:
        assert self._stack is not None
        kind = detect_format(self.path)
        paths = [self.path]
        if kind == "rosbag2":
            paths, kind = self._directory_files()
        else:
            self.format = kind
        self._is2 = kind != "rosbag1"
        if self.recover:
            self._open_recovering(paths, kind)
            return
        if kind != "rosbag2" and paths[0].suffix != _SUFFIX[kind]:
            paths = [self._alias(p, _SUFFIX[kind]) for p in paths]
        try:
            for path in paths:
                reader: Reader1 | Reader2 = Reader2(path) if self._is2 else Reader1(path)
                reader.open()
                self._stack.callback(reader.close)
                self._readers.append(reader)
        except Exception as err:  # rosbags raises many kinds on damaged files.
            raise self._open_error(kind, err) from err
        self._conns = [c for r in self._readers for c in r.connections]
        self._load_types()

    def _open_error(self, kind: str, err: Exception) -> BagError:
        """The error for a file rosbags cannot open: damage (DataLossError) or not."""
        reason = error_reason(err)
        recover = "read what is intact with recover=True (ikt inspect / extract --recover)"
        if "mcap" in self.format and "end magic" in reason:
            return DataLossError(f"{self.path}: the MCAP file is truncated (no footer; was the "
                                 f"recording interrupted?); {recover}")
        if "not indexed" in reason or "index looks damaged" in reason:
            return DataLossError(f"{self.path}: the ROS 1 bag's index is missing or damaged "
                                 f"({reason}); run `rosbag reindex` on it, or {recover}")
        if kind != "rosbag1" and ("malformed" in reason or "not a database" in reason):
            return DataLossError(f"{self.path}: the sqlite3 file is damaged ({reason}: "
                                 f"truncated or corrupt); {recover}")
        return BagError(f"{self.path}: cannot read {self.format} bag: {reason}")

    def _open_recovering(self, paths: list[Path], kind: str) -> None:
        """Read every storage file with the recovering readers (module ``recovery``)."""
        assert self._stack is not None
        if kind == "rosbag2":
            paths = self._storage_files()
            if not paths:
                raise BagError(f"{self.path}: no .mcap or .db3 file to recover")
            kind = detect_format(paths[0])
        readers = {"mcap": McapRecovery, "db3": Db3Recovery, "rosbag1": Ros1Recovery}
        several = len(paths) > 1
        for path in paths:
            if detect_format(path) != kind:
                raise BagError(f"{self.path}: mixed storage files ({paths[0].name}, {path.name})")
            source = readers[kind](path, path)
            self._stack.callback(source.close)
            self._recovered.append(source)
            prefix = f"{path.name}: " if several else ""
            self.losses += [prefix + loss.describe() for loss in source.losses]
            self.lost_messages += source.lost
        self.recovered = True
        self._conns = [c for r in self._recovered for c in r.connections]
        self._load_types()
        for source in self._recovered:
            prefix = f"{source.path.name}: " if several else ""
            self.warnings += [prefix + n for n in source.notes]

    def _load_types(self) -> None:
        key = tuple(sorted({(c.msgtype, c.msgdef.format.name, c.msgdef.data, c.digest)
                            for c in self._conns}))
        self._store, warnings = schemas.bag_typestore(key, self._is2)
        self.warnings.extend(warnings)

    def _storage_files(self) -> list[Path]:
        """The directory's .mcap / .db3 files in split order (``bag_2`` before ``bag_10``)."""
        return sorted((p for p in self.path.iterdir() if p.suffix in (".mcap", ".db3")),
                      key=_split_order)

    def _directory_files(self) -> tuple[list[Path], str]:
        files = self._storage_files()
        for path in files:  # a FIFO or device named run_0.mcap: refused, never read
            check_regular(path, error=BagError, what="bag storage file")
        storage = "mcap" if any(p.suffix == ".mcap" for p in files) else "sqlite3"
        metadata = self.path / "metadata.yaml"
        if metadata.exists() or metadata.is_symlink():
            check_regular(metadata, error=BagError, what="bag metadata file")
            self.format = f"rosbag2-{storage}"
            return [self.path], "rosbag2"
        if not files:
            raise BagError(f"{self.path}: not a bag (no metadata.yaml and no .mcap or .db3 file)")
        kinds = {detect_format(p) for p in files}
        if len(kinds) != 1:
            raise BagError(f"{self.path}: no metadata.yaml and mixed storage files")
        self.format = f"rosbag2-{storage}"
        if len(files) > 1:
            self.warnings.append(f"no metadata.yaml: read the {len(files)} storage files in "
                                 f"split order ({', '.join(p.name for p in files)}); "
                                 "`ros2 bag reindex` restores the metadata")
        return files, kinds.pop()

    def _alias(self, path: Path, suffix: str) -> Path:
        """A symlink to ``path`` named with ``suffix`` (rosbags picks its reader by suffix)."""
        assert self._stack is not None
        folder = Path(self._stack.enter_context(tempfile.TemporaryDirectory(prefix="ikt-bag-")))
        alias = folder / f"{path.stem or 'bag'}{suffix}"
        alias.symlink_to(path.resolve())
        return alias

    def close(self) -> None:
        """Close the bag (idempotent)."""
        stack, self._stack = self._stack, None
        self._readers = []
        self._recovered = []
        if stack is not None:
            stack.close()

    # -- summary -------------------------------------------------------------------------------

    def _check_open(self) -> None:
        if self._stack is None:
            raise BagError(f"{self.path}: the bag is not open")

    @property
    def topics(self) -> dict[str, TopicInfo]:
        """Every topic in the bag, sorted by name (counts summed over connections)."""
        self._check_open()
        counts: dict[str, dict[str, int]] = {}
        known: dict[str, bool] = {}
        for conn in sorted(self._conns, key=lambda c: c.topic):
            per_type = counts.setdefault(conn.topic, {})
            per_type[conn.msgtype] = per_type.get(conn.msgtype, 0) + conn.msgcount
            known[conn.topic] = (known.get(conn.topic, True)
                                 and conn.msgtype in self._store.fielddefs)
        return {
            topic: TopicInfo(topic, next(iter(per_type)), sum(per_type.values()), known[topic],
                             tuple(per_type.items()))
            for topic, per_type in counts.items()
        }

    @property
    def message_count(self) -> int:
        """Messages in the bag, all topics."""
        self._check_open()
        return sum(c.msgcount for c in self._conns)

    @property
    def start_ns(self) -> int | None:
        """Log time of the first message (int ns), ``None`` for an empty bag."""
        self._check_open()
        if self.recovered:
            starts = [r.start_ns for r in self._recovered if r.start_ns is not None]
            return min(starts) if starts else None
        if not self.message_count:
            return None
        return min(r.start_time for r in self._readers if r.message_count)

    @property
    def end_ns(self) -> int | None:
        """Log time of the last message (int ns), ``None`` for an empty bag."""
        self._check_open()
        if self.recovered:
            ends = [r.end_ns for r in self._recovered if r.end_ns is not None]
            return max(ends) if ends else None
        if not self.message_count:
            return None
        # rosbags readers report the time just after the last message.
        return max(r.end_time for r in self._readers if r.message_count) - 1

    # -- messages ------------------------------------------------------------------------------

    def select(self, topics: Iterable[str] | None = None) -> list[Connection]:
        """The connections of ``topics`` (``None``: all), matching with or without a leading /."""
        self._check_open()
        if topics is None:
            return list(self._conns)
        wanted = {t.lstrip("/") for t in topics}
        return [c for c in self._conns if c.topic.lstrip("/") in wanted]

    def messages(
        self,
        topics: Iterable[str] | None = None,
        *,
        start_ns: int | None = None,
        stop_ns: int | None = None,
        on_error: OnError = "raise",
    ) -> Iterator[BagMessage]:
        """Deserialised messages of ``topics`` with log time in ``[start_ns, stop_ns)``."""
        conns = self.select(topics)
        unknown = sorted({c.msgtype for c in conns if c.msgtype not in self._store.fielddefs})
        if unknown:
            if on_error == "raise":
                raise BagError(
                    f"{self.path}: unknown message type(s) {', '.join(unknown)}: the bag has no "
                    "definition and they are not in ROS 2 Jazzy, ikt_ros_msgs or audio_common_msgs"
                )
            conns = [c for c in conns if c.msgtype not in unknown]
        for conn, t_ns, raw in self.raw_messages(conns, start_ns=start_ns, stop_ns=stop_ns):
            try:
                msg = self.deserialize(raw, conn.msgtype)
            except DataLossError as err:
                if on_error == "skip":
                    self.undecodable[conn.topic] += 1
                    continue
                raise DataLossError(f"{self.path}: message on {conn.topic} at log time {t_ns} "
                                    f"ns: {err}") from err.__cause__
            yield BagMessage(conn.topic, conn.msgtype, t_ns, msg)

    def is_known(self, msgtype: str) -> bool:
        """Whether messages of ``msgtype`` can be deserialised."""
        self._check_open()
        return msgtype in self._store.fielddefs

    def batch_decodable(self, msgtype: str) -> bool:
        """Whether messages of ``msgtype`` can go through :mod:`ikt_ros.io.batch_decode`.

        CDR bags only (not ROS 1), and only when the bag defines the type as the standard one.
        """
        self._check_open()
        from ikt_ros.io.batch_decode import standard_layout

        return self._is2 and standard_layout(self._store, msgtype)

    def deserialize(self, raw: bytes | memoryview, msgtype: str) -> Any:
        """One serialised message (CDR; ROS 1 for ``.bag``) -> message object.

        Raises :class:`DataLossError` (no file name) when the bytes do not decode.
        """
        try:
            return self._decode(self._store, raw, msgtype)
        except Exception as err:  # any failure means a damaged payload (or an older layout).
            legacy = schemas.legacy_typestore(msgtype, self._is2)
            if legacy is not None:
                try:  # recorded before fields were appended, without a definition of its own
                    return self._decode(legacy, raw, msgtype)
                except Exception:  # noqa: BLE001 - report the first failure below
                    pass
            raise DataLossError(f"cannot be decoded as {msgtype}: {error_reason(err)}") from err

    def _decode(self, store: Typestore, raw: bytes | memoryview, msgtype: str) -> Any:
        if self._is2:
            return store.deserialize_cdr(raw, msgtype)
        return store.deserialize_ros1(raw, msgtype)

    def raw_messages(
        self,
        connections: Sequence[Connection],
        *,
        start_ns: int | None = None,
        stop_ns: int | None = None,
    ) -> Iterator[tuple[Connection, int, bytes]]:
        """Serialised messages ``(connection, log t_ns, bytes)`` of ``connections``, time order."""
        self._check_open()
        if not connections:
            return
        source = self._merged(connections, start_ns, stop_ns)
        count = 0
        while True:
            try:
                item = next(source)
            except StopIteration:
                return
            except IktError:
                raise
            except Exception as err:  # rosbags raises many kinds on damaged files.
                raise DataLossError(
                    f"{self.path}: read {count} of {sum(c.msgcount for c in connections)} "
                    f"messages, then: {error_reason(err)}; read what is intact with recover=True "
                    "(ikt inspect / extract --recover)"
                ) from err
            count += 1
            yield item

    def _merged(
        self, connections: Sequence[Connection], start: int | None, stop: int | None
    ) -> Iterator[tuple[Connection, int, bytes]]:
        """Messages of every storage file, merged by log time."""
        wanted = {id(c) for c in connections}
        sources: list[Iterator[tuple[Connection, int, bytes]]] = []
        for reader in self._readers:
            mine = [c for c in reader.connections if id(c) in wanted]
            if mine:
                sources.append(reader.messages(connections=mine, start=start, stop=stop))
        for recovered in self._recovered:
            mine = [c for c in recovered.connections if id(c) in wanted]
            if mine:
                sources.append(recovered.messages(mine, start, stop))
        if len(sources) == 1:
            return sources[0]
        return heapq.merge(*sources, key=lambda item: item[1])


def read_messages(
    path: PathLike,
    topics: Iterable[str] | None = None,
    *,
    start_ns: int | None = None,
    stop_ns: int | None = None,
    on_error: OnError = "raise",
) -> Iterator[BagMessage]:
    """Open ``path``, yield :class:`BagMessage` s of ``topics`` in log-time order, close."""
    with BagReader(path) as bag:
        yield from bag.messages(topics, start_ns=start_ns, stop_ns=stop_ns, on_error=on_error)


def _split_order(path: Path) -> tuple[str, int, str]:
    """Sort key of rosbag2 split files: ``run_0``, ``run_1``, ..., ``run_10``."""
    match = re.fullmatch(r"(.*?)(\d+)", path.stem)
    if match is None:
        return (path.stem, -1, path.suffix)
    return (match.group(1), int(match.group(2)), path.suffix)
