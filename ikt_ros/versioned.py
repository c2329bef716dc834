"""Reading the JSON header of our versioned folders (feature datasets, model bundles)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from ikt_ros.errors import IktError
from ikt_ros.files import read_bounded
from ikt_ros.limits import MAX_JSON_BYTES


def read_versioned_json(
    path: Path,
    *,
    fmt: str,
    version_key: str,
    version: int,
    error: type[IktError],
    kind: str,
    missing: str,
    upgrade: str = "",
    checksum: str | None = None,
) -> dict[str, Any]:
    """Parse ``path`` and check its ``format`` and ``version_key`` fields.

    Raises ``error`` with ``missing`` when the file is absent, and with a message naming the
    file when it does not parse, is of another format or of another version (``kind`` names
    the folder type in that message, ``upgrade`` is appended as advice). The file must be a
    regular file inside its folder, at most :data:`~ikt_ros.limits.MAX_JSON_BYTES`; with
    ``checksum`` (the name of a file beside it holding the SHA-256 of its bytes, as
    ``sha256sum`` writes it) its bytes are checked against that first.
    """
    if not (path.exists() or path.is_symlink()):
        raise error(missing)
    raw = read_bounded(path, MAX_JSON_BYTES, error=error, inside=path.parent,
                       what=f"{kind} {path.stem}")
    if checksum is not None:
        _check_sum(path, raw, path.parent / checksum, error)
    try:
        data = json.loads(raw.decode("utf-8"))
    except (ValueError, RecursionError) as err:  # RecursionError: absurd nesting
        raise error(f"{path}: unreadable {path.stem} ({err})") from err
    if not isinstance(data, dict) or data.get("format") != fmt:
        raise error(f"{path}: not an {fmt} {path.stem}")
    if data.get(version_key) != version:
        raise error(
            f"{path}: {kind} format version {data.get(version_key)!r}, this ikt_ros reads "
            f"version {version}{upgrade}"
        )
    return data


def checksum_line(raw: bytes, name: str) -> bytes:
    """The ``sha256sum`` line of ``raw`` stored as ``name``."""
    return f"{hashlib.sha256(raw).hexdigest()}  {name}\n".encode("ascii")


def _check_sum(path: Path, raw: bytes, sum_path: Path, error: type[IktError]) -> None:
    if not (sum_path.exists() or sum_path.is_symlink()):
        raise error(f"{path}: no {sum_path.name} beside it (written by an older ikt_ros, or "
                    "removed); refused")
    text = read_bounded(sum_path, 4096, error=error, inside=path.parent, what="checksum file")
    if text.strip() != checksum_line(raw, path.name).strip():
        raise error(f"{path}: does not match {sum_path.name} (edited, tampered or truncated)")
