"""Reading the JSON header of our versioned folders (feature datasets, model bundles)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from ikt_ros.errors import IktError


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
) -> dict[str, Any]:
    """Parse ``path`` and check its ``format`` and ``version_key`` fields.

    Raises ``error`` with ``missing`` when the file is absent, and with a message naming the
    file when it does not parse, is of another format or of another version (``kind`` names
    the folder type in that message, ``upgrade`` is appended as advice).
    """
    if not path.is_file():
        raise error(missing)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError) as err:  # RecursionError: absurd nesting
        raise error(f"{path}: unreadable {path.stem} ({err})") from err
    if not isinstance(data, dict) or data.get("format") != fmt:
        raise error(f"{path}: not an {fmt} {path.stem}")
    if data.get(version_key) != version:
        raise error(
            f"{path}: {kind} format version {data.get(version_key)!r}, this ikt_ros reads "
            f"version {version}{upgrade}"
        )
    return data
