"""Read the intact rows of a damaged rosbag2 sqlite3 file (truncated, or with corrupt pages).

sqlite refuses a file shorter than its header says ("database disk image is malformed").
:class:`Db3Recovery` reads such a file from a copy whose header size field is cleared (sqlite
then sizes the database by the file), walks the ``messages`` table in row-id order and steps
over damaged pages:

- rows in damaged pages are skipped; as rosbag2 numbers its rows 1, 2, 3, ... the skipped ids
  count the messages lost exactly (``rows 101-180 are in damaged pages: 80 messages lost``);
- rows cut off at the end of a truncated file are estimated from the missing bytes.

Then the rows are read in log-time order. An intact file is read in place (read-only), a
truncated one from a copy in a temporary folder (removed by :meth:`close`).

Used by :class:`ikt_ros.io.bags.BagReader` with ``recover=True``; not meant to be used directly.
"""

from __future__ import annotations

import shutil
import sqlite3
import tempfile
from collections import Counter
from collections.abc import Iterator, Sequence
from pathlib import Path
from urllib.parse import quote

import numpy as np
import numpy.typing as npt
from rosbags.interfaces import (
    Connection,
    ConnectionExtRosbag2,
    MessageDefinition,
    MessageDefinitionFormat,
)

from ikt_ros.errors import BagError
from ikt_ros.io.recovery import Loss, Raw, RecoveredFile, estimate

__all__ = ["Db3Recovery"]

_FORMATS = {"ros2msg": MessageDefinitionFormat.MSG, "ros2idl": MessageDefinitionFormat.IDL}
_BATCH = 512
I64 = npt.NDArray[np.int64]
_PROBE_LIMIT = 1 << 31


class Db3Recovery(RecoveredFile):
    """The readable rows of one sqlite3 storage file (see the module docstring)."""

    def __init__(self, path: Path, shown: Path) -> None:
        super().__init__(path, shown)
        self._tmp: str | None = None
        self._ids = np.zeros(0, dtype=np.int64)
        self._topic_ids = np.zeros(0, dtype=np.int64)
        self._by_id: dict[int, Connection] = {}
        self._con: sqlite3.Connection | None = None
        try:
            self._con = self._connect()
            self._scan()
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        """Close the database and remove the temporary copy (idempotent)."""
        con = self._con
        if con is not None:
            con.close()
            self._con = None
        if self._tmp is not None:
            shutil.rmtree(self._tmp, ignore_errors=True)
            self._tmp = None

    def _connect(self) -> sqlite3.Connection:
        head = self.path.open("rb").read(100)
        size = self.path.stat().st_size
        page = int.from_bytes(head[16:18], "big") if len(head) >= 100 else 0
        page = 65536 if page == 1 else page
        pages = int.from_bytes(head[28:32], "big") if len(head) >= 100 else 0
        self._expected = pages * page
        self._missing = max(self._expected - size, 0)
        target = self.path
        if self._missing:
            self._tmp = tempfile.mkdtemp(prefix="ikt-db3-")
            target = Path(self._tmp) / "bag.db3"
            shutil.copyfile(self.path, target)
            with target.open("r+b") as handle:
                handle.seek(28)
                handle.write(b"\0\0\0\0")  # in-header size: 0 = size the database by the file
            self.notes.append(f"the file holds {size} of the {self._expected} bytes its header "
                              "says: it was cut short")
        try:
            return sqlite3.connect(f"file:{quote(str(target))}?mode=ro", uri=True)
        except sqlite3.Error as err:
            raise BagError(f"{self.shown}: cannot open the sqlite3 file ({err})") from err

    def _scan(self) -> None:
        con = self._con
        assert con is not None
        try:
            topics = con.execute("SELECT id, name, type, serialization_format FROM topics"
                                 ).fetchall()
        except sqlite3.Error as err:
            raise BagError(f"{self.shown}: the topics table is unreadable ({err}); nothing "
                           "can be recovered") from err
        definitions: dict[str, MessageDefinition] = {}
        try:
            rows = con.execute("SELECT topic_type, encoding, encoded_message_definition FROM "
                               "message_definitions").fetchall()
        except sqlite3.Error:
            rows = []  # older bags have no definitions table: the built-in types are used
        for msgtype, encoding, text in rows:
            fmt = _FORMATS.get(str(encoding), MessageDefinitionFormat.NONE)
            if fmt is not MessageDefinitionFormat.NONE:
                definitions[str(msgtype)] = MessageDefinition(fmt, str(text))
        ids, topic_ids, times = self._walk(con)
        order = np.lexsort((ids, times))
        self._ids, self._topic_ids = ids[order], topic_ids[order]
        if times.size:
            self.start_ns, self.end_ns = int(times.min()), int(times.max())
        counts = Counter(topic_ids.tolist())
        none = MessageDefinition(MessageDefinitionFormat.NONE, "")
        for tid, name, msgtype, serialization in topics:
            if serialization != "cdr":
                raise BagError(f"{self.shown}: topic {name}: serialisation {serialization!r} "
                               "is not supported (only cdr)")
            conn = Connection(int(tid), str(name), str(msgtype),
                              definitions.get(str(msgtype), none), "", counts[int(tid)],
                              ConnectionExtRosbag2("cdr", []), self)
            self.connections.append(conn)
            self._by_id[int(tid)] = conn
        if self._missing:
            read = int(ids.size)
            self.losses.append(Loss(
                f"the end of the file ({self._missing} bytes missing)",
                "is cut off: the recording was interrupted",
                estimated=estimate(self._missing, self._expected - self._missing, read)))

    def _walk(self, con: sqlite3.Connection) -> tuple[I64, I64, I64]:
        """Row ids, topic ids and log times of the readable rows, in row-id order.

        Rows are read in batches; a batch that fails is halved down to single rows, so every
        readable row before a damaged page is kept, then :meth:`_resume` steps over the damage.
        """
        ids: list[int] = []
        topic_ids: list[int] = []
        times: list[int] = []
        last = 0
        limit = _BATCH
        query = ("SELECT id, topic_id, timestamp, length(data) FROM messages WHERE id >= ? "
                 "ORDER BY id LIMIT ?")  # length(): the data pages are read too
        while True:
            try:
                rows = con.execute(query, (last + 1, limit)).fetchall()
            except sqlite3.DatabaseError:
                if limit > 1:
                    limit //= 2
                    continue
                resume = self._resume(con, last)
                if resume is None:
                    if not self._missing:
                        self.losses.append(Loss(f"the rows after id {last}",
                                                "are in damaged pages"))
                    break
                self.losses.append(Loss(f"rows {last + 1}-{resume - 1}", "are in damaged pages",
                                        messages=resume - last - 1))
                last = resume - 1
                limit = _BATCH
                continue
            if not rows:
                break
            for rid, tid, t_ns, _ in rows:
                ids.append(int(rid))
                topic_ids.append(int(tid))
                times.append(int(t_ns))
            last = int(rows[-1][0])
            limit = _BATCH
        return (np.array(ids, dtype=np.int64), np.array(topic_ids, dtype=np.int64),
                np.array(times, dtype=np.int64))

    @staticmethod
    def _first_from(con: sqlite3.Connection, rid: int) -> int | None:
        """The first row id >= ``rid`` if its page reads; raises when the lookup fails."""
        row = con.execute("SELECT id FROM messages WHERE id >= ? ORDER BY id LIMIT 1",
                          (rid,)).fetchone()
        return None if row is None else int(row[0])

    def _resume(self, con: sqlite3.Connection, last: int) -> int | None:
        """The first readable row after the damaged one that follows row ``last``.

        Lookups from ``last + 1`` fail (or that row's data does); probe ahead in growing steps
        until one reads, then bisect back to the first id whose lookup reads.
        """
        failed = last + 1
        step = 1
        while True:
            probe = failed + step
            if probe > _PROBE_LIMIT:
                return None
            try:
                found = self._first_from(con, probe)
            except sqlite3.DatabaseError:
                step *= 2
                continue
            if found is None:
                return None
            break
        lo, hi = failed + step // 2, probe  # a lookup from lo failed (or is the damaged row)
        while hi - lo > 1:
            mid = (lo + hi) // 2
            try:
                self._first_from(con, mid)
            except sqlite3.DatabaseError:
                lo = mid
            else:
                hi = mid
        try:
            return self._first_from(con, hi)
        except sqlite3.DatabaseError:  # pragma: no cover - it read a moment ago
            return found

    def messages(
        self, connections: Sequence[Connection], start: int | None, stop: int | None
    ) -> Iterator[Raw]:
        """``(connection, log t_ns, raw CDR bytes)`` of ``connections`` in ``[start, stop)``."""
        wanted = np.array([c.id for c in connections if c.owner is self], dtype=np.int64)
        con = self._con
        if not wanted.size or con is None:
            return
        ids = self._ids[np.isin(self._topic_ids, wanted)]
        for first in range(0, ids.size, _BATCH):
            batch = [int(i) for i in ids[first: first + _BATCH]]
            marks = ",".join("?" * len(batch))
            try:
                rows = con.execute(f"SELECT id, topic_id, timestamp, data FROM messages WHERE "
                                   f"id IN ({marks})", batch).fetchall()
            except sqlite3.DatabaseError as err:
                raise BagError(f"{self.shown}: rows read a moment ago are unreadable now "
                               f"({err})") from err
            by_id = {int(r[0]): r for r in rows}
            for rid in batch:
                _, tid, t_ns, data = by_id[rid]
                t_ns = int(t_ns)
                if (start is None or t_ns >= start) and (stop is None or t_ns < stop):
                    yield self._by_id[int(tid)], t_ns, bytes(data)
