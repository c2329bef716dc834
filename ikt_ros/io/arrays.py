"""Bounded readers for the array files of datasets and bundles (issue 13, classes 4, 5, 13).

- :func:`read_hashed` reads one file of a folder: a regular file whose real path stays inside
  the folder (:func:`ikt_ros.files.open_regular`), at most a size bound, hashed with SHA-256 in
  streaming chunks while it is read; the size is checked from ``fstat`` before the first byte
  is read, so a 3 GB sparse file is refused without going into memory.
- :func:`load_npz` opens an ``.npz`` archive from those bytes and checks, before any array is
  loaded, every entry's declared decompressed size and their total (a zip bomb is refused from
  its directory); then, entry by entry, its ``.npy`` header (the form ``numpy.save`` writes
  parsed with a strict pattern, any other by numpy's own header reader): shape, dtype (no
  objects, so no pickles) and that ``prod(shape) * itemsize`` is what
  the entry holds, and only then its data, in the same pass (one decompression per entry;
  ``zipfile`` never returns more than an entry's declared ``file_size``; its CRC catches the
  rest).

Bounds: :data:`ikt_ros.limits.MAX_ARRAY_BYTES` per array (and per decompressed entry),
:data:`ikt_ros.limits.MAX_ARRAY_FILE_BYTES` per file. Errors are the caller's class (a
:class:`~ikt_ros.errors.DatasetError` or :class:`~ikt_ros.errors.BundleError`) naming the file.
"""

from __future__ import annotations

import hashlib
import io
import lzma
import math
import os
import re
import struct
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from ikt_ros.errors import IktError, error_reason
from ikt_ros.files import open_regular
from ikt_ros.limits import MAX_ARRAY_BYTES, MAX_ARRAY_FILE_BYTES

CHUNK = 1 << 20
MAX_ENTRIES = 100_000
"""Most entries in one ``.npz`` archive."""


def read_hashed(path: Path, *, folder: Path, error: type[IktError],
                limit: int = MAX_ARRAY_FILE_BYTES) -> tuple[bytes, str]:
    """The content of ``path`` (a regular file inside ``folder``) and its SHA-256 hex digest."""
    digest = hashlib.sha256()
    out = bytearray()
    with open_regular(path, error=error, inside=folder) as handle:
        size = os.fstat(handle.fileno()).st_size
        if size > limit:
            raise error(f"{path}: {size} bytes, more than the {limit}-byte limit; refused "
                        "before reading")
        while chunk := handle.read(CHUNK):
            out += chunk
            digest.update(chunk)
            if len(out) > limit:
                raise error(f"{path}: grew past the {limit}-byte limit while being read")
    return bytes(out), digest.hexdigest()


_LOCAL = struct.Struct("<4s22xHH")  # signature, ..., file name length, extra field length


def _stored(payload: memoryview, info: zipfile.ZipInfo) -> memoryview | None:
    """The bytes of a stored (uncompressed, unencrypted) entry, located by its local header in
    ``payload`` and checked as ``zipfile`` checks them (signature, file name, size, CRC-32);
    None for any other entry or anything that does not add up (``zipfile`` then reads it, and
    reports what is wrong). ``numpy.savez`` stores entries so: no inflate, no per-entry file
    object (issue 16: 1,428 entries per bundle load)."""
    if info.compress_type != zipfile.ZIP_STORED or info.flag_bits & 0x1 \
            or info.compress_size != info.file_size:
        return None
    at = info.header_offset
    if at < 0 or at + _LOCAL.size > len(payload):
        return None
    signature, name_length, extra_length = _LOCAL.unpack_from(payload, at)
    if signature != b"PK\x03\x04":
        return None
    name_at = at + _LOCAL.size
    name = info.orig_filename.encode("utf-8" if info.flag_bits & 0x800 else "cp437")
    if payload[name_at:name_at + name_length] != name:
        return None
    start = name_at + name_length + extra_length
    data = payload[start:start + info.file_size]
    if len(data) != info.file_size or zlib.crc32(data) != info.CRC:
        return None
    return data


ARRAY_KINDS = "biufU"
"""The dtype kinds our datasets and bundles hold (their writers store float64, int64 and
unicode text): complex numbers, dates, raw bytes or records in an archive are refused at
load, not cast later without a word."""


def _read_entry(archive: zipfile.ZipFile, info: zipfile.ZipInfo, where: str,
                error: type[IktError], limit: int,
                payload: memoryview | None = None) -> npt.NDArray[Any]:
    """One ``.npy`` entry (its declared size already checked by :func:`load_npz`): its header
    checked against the limits, then its data read once (from ``payload``, the archive's
    bytes, when the entry is stored: :func:`_stored`)."""
    stored = _stored(payload, info) if payload is not None else None
    with (io.BytesIO(stored) if stored is not None else archive.open(info)) as fp:
        shape, fortran, dtype = _checked_header(fp)
        header_bytes = fp.tell()
        if dtype.hasobject:
            raise error(f"{where}: entry {info.filename!r} holds Python objects (dtype "
                        f"{dtype}); refused (no pickles)")
        if dtype.kind not in ARRAY_KINDS:
            raise error(f"{where}: entry {info.filename!r} has dtype {dtype}; expected "
                        "booleans, integers, real numbers or text")
        if any(int(n) < 0 for n in shape):
            raise error(f"{where}: entry {info.filename!r} declares a negative shape {shape}")
        nbytes = math.prod(int(n) for n in shape) * dtype.itemsize
        if nbytes > limit:
            raise error(f"{where}: entry {info.filename!r} declares shape {shape} of {dtype} "
                        f"({nbytes} bytes), more than the {limit}-byte limit")
        if header_bytes + nbytes != info.file_size:
            raise error(f"{where}: entry {info.filename!r} declares shape {shape} of {dtype} "
                        f"({nbytes} bytes) but holds {info.file_size - header_bytes}")
        data = bytearray(fp.read(nbytes) if stored is None  # bytearray: a writable array
                         else stored[header_bytes:header_bytes + nbytes])
    if len(data) != nbytes:  # pragma: no cover - zipfile checks sizes and CRCs itself
        raise error(f"{where}: entry {info.filename!r} is truncated")
    flat = np.frombuffer(data, dtype=dtype)
    if fortran:
        fortran_array: npt.NDArray[Any] = flat.reshape(shape[::-1]).T
        return fortran_array
    return flat.reshape(shape)


_MAGIC = b"\x93NUMPY"
_HEADER = re.compile(r"\{'descr': '([<>|=]?[A-Za-z][0-9]*)', 'fortran_order': (True|False), "
                     r"'shape': \(((?:[0-9]+, )*(?:[0-9]+,?)?)\), \} *\n")
"""The header ``numpy.save`` writes (numpy's ``_write_array_header``: a dict literal with
these keys in this order, padded with spaces to a newline); anything else goes to numpy's own
reader."""


def _header(fp: Any) -> tuple[tuple[int, ...], bool, np.dtype[Any]]:
    """``(shape, fortran order, dtype)`` from a ``.npy`` header (the stream is left at the
    data). The common header is parsed with a strict pattern: numpy's reader evaluates the
    dict with ``ast.literal_eval``, a tenth of a millisecond per entry, which a bundle of
    1,400 arrays pays at every load (issue 16); an unusual header gets numpy's reader."""
    magic = fp.read(8)
    if len(magic) == 8 and magic[:6] == _MAGIC and magic[6] in (1, 2, 3) and magic[7] == 0:
        wide = magic[6] > 1
        size = fp.read(4 if wide else 2)
        length = int.from_bytes(size, "little") if len(size) == (4 if wide else 2) else -1
        text = fp.read(length) if 0 <= length <= 10_000 else b""
        found = _HEADER.fullmatch(text.decode("latin1")) if len(text) == length else None
        if found is not None and (magic[6] < 3 or text.isascii()):
            descr, order, dims = found.groups()
            return (tuple(int(d) for d in dims.split(",") if d.strip()), order == "True",
                    np.dtype(descr))
        fp = io.BytesIO(magic + size + text)  # not numpy.save's form: numpy's reader decides
    else:
        fp = io.BytesIO(magic)
    version = np.lib.format.read_magic(fp)
    if version == (1, 0):
        return np.lib.format.read_array_header_1_0(fp)
    if version in ((2, 0), (3, 0)):
        return np.lib.format.read_array_header_2_0(fp)
    raise ValueError(f"unsupported .npy version {version}")  # pragma: no cover


ARCHIVE_BYTES_ERRORS: tuple[type[Exception], ...] = (OSError, EOFError, zlib.error,
                                                     lzma.LZMAError)
"""What reading a damaged archive's *bytes* raises (a deflated or LZMA entry raises
``zlib.error`` or ``lzma.LZMAError``, neither an ``OSError``; bzip2's is), as opposed to a
damaged header's text: :func:`_checked_header` lets these through and :func:`load_npz` turns
them, with the rest of :data:`UNREADABLE_ARCHIVE`, into its one-line error."""


def _checked_header(fp: Any) -> tuple[tuple[int, ...], bool, np.dtype[Any]]:
    """:func:`_header`, whose every failure is a ``ValueError``: a damaged header makes
    ``np.dtype`` raise ``TypeError`` (``'<q9'``) and numpy's reader, which tokenizes and
    evaluates the text, whatever its tokenizer or parser meets (``SyntaxError``,
    ``tokenize.TokenError``, ...). All of them mean the same thing here."""
    try:
        return _header(fp)
    except ARCHIVE_BYTES_ERRORS:
        raise  # reading the archive's bytes failed, not the header's text: load_npz says so
    except Exception as err:
        raise ValueError(f"unreadable .npy header ({error_reason(err)})") from err


UNREADABLE_ARCHIVE: tuple[type[Exception], ...] = (
    *ARCHIVE_BYTES_ERRORS, ValueError, zipfile.BadZipFile, KeyError, NotImplementedError,
    RuntimeError)
"""What ``zipfile`` and numpy's header reader raise for a damaged archive (its bytes,
:data:`ARCHIVE_BYTES_ERRORS`, or its structure), turned into :func:`load_npz`'s one-line
error."""


def load_npz(payload: bytes, where: str, *, error: type[IktError],
             limit: int = MAX_ARRAY_BYTES) -> dict[str, npt.NDArray[Any]]:
    """Every array of the ``.npz`` archive ``payload``, checked before loading (see above)."""
    view = memoryview(payload)
    try:
        with zipfile.ZipFile(io.BytesIO(payload)) as archive:
            infos = archive.infolist()
            if len(infos) > MAX_ENTRIES:
                raise error(f"{where}: {len(infos)} entries, more than {MAX_ENTRIES}")
            for info in infos:  # every declared size, from the directory, before any read
                if info.file_size > limit:
                    raise error(f"{where}: entry {info.filename!r} declares {info.file_size} "
                                f"bytes decompressed, more than the {limit}-byte limit")
            total = sum(info.file_size for info in infos)
            if total > MAX_ARRAY_FILE_BYTES:
                raise error(f"{where}: more than {MAX_ARRAY_FILE_BYTES} bytes decompressed")
            arrays: dict[str, npt.NDArray[Any]] = {}
            for info in infos:
                key = info.filename[:-4] if info.filename.endswith(".npy") else info.filename
                if key in arrays:
                    raise error(f"{where}: entry {info.filename!r} appears twice")
                arrays[key] = _read_entry(archive, info, where, error, limit, view)
            return arrays
    except IktError:
        raise
    except UNREADABLE_ARCHIVE as err:
        raise error(f"{where}: unreadable arrays ({error_reason(err)})") from err
