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
  A rosbag2 directory whose ``metadata.yaml`` is missing is read from the storage files in it.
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
- A truncated MCAP file (recording killed, no footer) raises :class:`DataLossError`; with
  ``BagReader(path, recover=True)`` its complete records are read with the ``mcap`` library.

Writing: :class:`BagWriter` and :func:`write_bag` live in :mod:`ikt_ros.io.bag_writer` and are
re-exported here::

    with BagWriter(tmp / "bag", storage="mcap") as bag:       # or storage="sqlite3"
        bag.add_topic("/joint_states", "sensor_msgs/msg/JointState", qos="sensor_data")
        bag.write("/joint_states", t_ns, msg)                 # msg: a typestore message object
    write_bag(path, [(topic, msgtype, t_ns, msg), ...], storage="mcap")
"""

from __future__ import annotations

import heapq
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

from ikt_ros.errors import BagError, DataLossError, IktError
from ikt_ros.io import schemas
from ikt_ros.io.bag_writer import QOS_PRESETS, BagWriter, PathLike, Storage, write_bag
from ikt_ros.io.mcap_recovery import McapStream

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
    """A topic of a bag: its type, how many messages it holds, and whether the type is known."""

    topic: str
    msgtype: str
    count: int
    known: bool


def detect_format(path: Path) -> str:
    """The kind of bag at ``path``, told from its first bytes.

    ``'rosbag2'`` (a directory), ``'mcap'``, ``'db3'`` or ``'rosbag1'``; else :class:`BagError`.
    """
    if path.is_dir():
        return "rosbag2"
    if not path.exists():
        raise BagError(f"{path}: no such file or directory")
    try:
        with path.open("rb") as handle:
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
        """True when a truncated MCAP file was read with ``recover=True``."""
        self.undecodable: Counter[str] = Counter()
        """Messages per topic that could not be deserialised (``on_error="skip"``)."""
        self._stack: ExitStack | None = None
        self._readers: list[Reader1 | Reader2] = []
        self.warnings: list[str] = []
        """Non-fatal findings, e.g. a type hash that differs from its embedded definition."""
        self._stream: McapStream | None = None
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
            if self.path.suffix != _SUFFIX[kind]:
                paths = [self._alias(self.path, _SUFFIX[kind])]
        self._is2 = kind != "rosbag1"
        try:
            for path in paths:
                reader: Reader1 | Reader2 = Reader2(path) if self._is2 else Reader1(path)
                reader.open()
                self._stack.callback(reader.close)
                self._readers.append(reader)
        except Exception as err:  # rosbags raises many kinds on damaged files.
            reason = _reason(err)
            if kind == "mcap" and "end magic" in reason:
                if not self.recover:
                    raise DataLossError(
                        f"{self.path}: the MCAP file is truncated (no footer; was the recording "
                        "interrupted?); read what it holds with recover=True "
                        "(ikt inspect --recover)"
                    ) from err
                self._stream = McapStream(paths[0], self.path)
                self._conns = self._stream.connections
                self.recovered = True
                self._load_types()
                return
            if "not indexed" in reason:
                reason += " (run `rosbag reindex` on it)"
            raise BagError(f"{self.path}: cannot read {self.format} bag: {reason}") from err
        self._conns = [c for r in self._readers for c in r.connections]
        self._load_types()

    def _load_types(self) -> None:
        key = tuple(sorted({(c.msgtype, c.msgdef.format.name, c.msgdef.data, c.digest)
                            for c in self._conns}))
        self._store, warnings = schemas.bag_typestore(key, self._is2)
        self.warnings = list(warnings)

    def _directory_files(self) -> tuple[list[Path], str]:
        files = sorted(p for p in self.path.iterdir() if p.suffix in (".mcap", ".db3"))
        storage = "mcap" if any(p.suffix == ".mcap" for p in files) else "sqlite3"
        if (self.path / "metadata.yaml").is_file():
            self.format = f"rosbag2-{storage}"
            return [self.path], "rosbag2"
        if not files:
            raise BagError(f"{self.path}: not a bag (no metadata.yaml and no .mcap or .db3 file)")
        kinds = {detect_format(p) for p in files}
        if len(kinds) != 1:
            raise BagError(f"{self.path}: no metadata.yaml and mixed storage files")
        self.format = f"rosbag2-{storage}"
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
        self._stream = None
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
        out: dict[str, TopicInfo] = {}
        for conn in sorted(self._conns, key=lambda c: c.topic):
            known = conn.msgtype in self._store.fielddefs
            if (have := out.get(conn.topic)) is not None:
                known = have.known and known
                out[conn.topic] = TopicInfo(conn.topic, have.msgtype, have.count + conn.msgcount,
                                            known)
            else:
                out[conn.topic] = TopicInfo(conn.topic, conn.msgtype, conn.msgcount, known)
        return out

    @property
    def message_count(self) -> int:
        """Messages in the bag, all topics."""
        self._check_open()
        return sum(c.msgcount for c in self._conns)

    @property
    def start_ns(self) -> int | None:
        """Log time of the first message (int ns), ``None`` for an empty bag."""
        self._check_open()
        if self._stream is not None:
            return self._stream.start_ns
        if not self.message_count:
            return None
        return min(r.start_time for r in self._readers if r.message_count)

    @property
    def end_ns(self) -> int | None:
        """Log time of the last message (int ns), ``None`` for an empty bag."""
        self._check_open()
        if self._stream is not None:
            return self._stream.end_ns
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

    def deserialize(self, raw: bytes | memoryview, msgtype: str) -> Any:
        """One serialised message (CDR; ROS 1 for ``.bag``) -> message object.

        Raises :class:`DataLossError` (no file name) when the bytes do not decode.
        """
        store = self._store
        try:
            if self._is2:
                return store.deserialize_cdr(raw, msgtype)
            return store.deserialize_ros1(raw, msgtype)
        except Exception as err:  # any failure means a damaged payload.
            raise DataLossError(f"cannot be decoded as {msgtype}: {_reason(err)}") from err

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
        if self._stream is not None:
            source: Iterator[tuple[Connection, int, bytes]] = self._stream.messages(
                connections, start_ns, stop_ns
            )
        else:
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
                    f"messages, then: {_reason(err)}"
                ) from err
            count += 1
            yield item

    def _merged(
        self, connections: Sequence[Connection], start: int | None, stop: int | None
    ) -> Iterator[tuple[Connection, int, bytes]]:
        """Messages of every storage file, merged by log time."""
        wanted = {id(c) for c in connections}
        sources = []
        for reader in self._readers:
            mine = [c for c in reader.connections if id(c) in wanted]
            if mine:
                sources.append(reader.messages(connections=mine, start=start, stop=stop))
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


def _reason(err: BaseException) -> str:
    text = str(err).strip() or type(err).__name__
    return text.rstrip(".")
