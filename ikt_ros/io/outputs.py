"""Where commands write: claim an output before any work, write it whole, replace only ours.

One mechanism for every output a command writes, so no command can delete or overwrite what it
did not create:

- :func:`claim_folder` / :func:`claim_file` run *before* any work (a long training must not end
  in a refusal). A missing path or an empty folder is free. Anything else is refused unless the
  user passed ``--overwrite``; even then a folder is replaced only when it is one of ours (a
  bundle or a dataset, recognised by its manifest / index and holding nothing but the files that
  manifest names), and a file only when it is a regular file (never a folder, a device or a
  symlink).
- :func:`publish_folder` moves a completely written temporary folder into place (made by
  :func:`staging_folder` in the same parent, so the rename is atomic); an existing folder is
  checked again with the same rule and only then removed. A crash leaves the old output or
  none, never a mixture.
- :func:`atomic_file` writes a file under a temporary name in the same folder and renames it
  into place only when the ``with`` block ends without an error.
- :func:`staged_path` does the same for outputs that another library writes by path (a bag
  folder, a bare ``.mcap``): it hands out a path inside a staging folder and moves what was
  written there into place only when the block ends without an error.
- :func:`check_plot_suffix` refuses a figure name matplotlib cannot write, at claim time.

Errors are :class:`~ikt_ros.errors.OutputError` naming the flag and the path.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from ikt_ros.errors import IktError, OutputError, error_reason

PathLike = str | os.PathLike[str]


@dataclass(frozen=True)
class FolderKind:
    """A kind of output folder we write, and how to recognise one of ours.

    ``marker``: the JSON file that identifies it; ``format``: the value of its ``"format"`` key;
    ``entries``: the names such a folder may hold, from the parsed marker document.
    """

    name: str
    marker: str
    format: str
    entries: Callable[[dict[str, Any]], set[str]]


BUNDLE = FolderKind(
    "bundle", "manifest.json", "ikt_ros.bundle",
    lambda doc: {"manifest.json", "manifest.sha256",
                 *(str(n) for n in dict(doc.get("files") or {}))},
)
DATASET = FolderKind(
    "dataset", "index.json", "ikt_ros.dataset", lambda doc: {"index.json", "arrays.npz"},
)


def _default_mode(base: int) -> int:
    """``base`` less the process umask: the mode ``open`` / ``mkdir`` would have given."""
    umask = os.umask(0)
    os.umask(umask)
    return base & ~umask


def _describe(path: Path) -> str:
    if path.is_symlink():
        return "a symbolic link"
    if path.is_dir():
        return "a folder"
    if path.is_file():
        return "a file"
    return "not a regular file or folder"


def foreign_entries(path: Path, kind: FolderKind) -> list[str]:
    """Names in folder ``path`` that make it not one of our ``kind`` folders (empty: ours)."""
    marker = path / kind.marker
    try:
        if marker.is_symlink() or not marker.is_file():
            raise OSError("no marker")
        doc = json.loads(marker.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return [f"no {kind.name} {kind.marker}"]
    if not isinstance(doc, dict) or doc.get("format") != kind.format:
        return [f"{kind.marker} is not an ikt_ros {kind.name}'s"]
    allowed = kind.entries(doc)
    return sorted(
        p.name for p in path.iterdir()
        if p.name not in allowed or p.is_symlink() or not p.is_file()
    )


def _probe_writable(target: Path, flag: str) -> None:
    """Refuse now, before any work, an output whose folder cannot take a new file (read-only,
    no permission, a file where a folder should be): a temporary file is made and removed in
    the nearest existing ancestor folder."""
    folder = target.parent
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    if not folder.is_dir():
        raise OutputError(f"{flag} {target}: {folder} is not a folder")
    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".ikt-probe-")
    except OSError as err:
        raise OutputError(f"{flag} {target}: cannot write in {folder} ({error_reason(err)})"
                          ) from err
    os.close(fd)
    os.unlink(probe)


def claim_folder(path: PathLike, kind: FolderKind, *, overwrite: bool, flag: str = "-o") -> Path:
    """Check that a ``kind`` folder may be written at ``path``; call before any work.

    Raises :class:`OutputError` when ``path`` exists and is not an empty folder, unless
    ``overwrite`` and it is one of our ``kind`` folders (see :func:`foreign_entries`).
    """
    target = Path(path)
    if not target.exists() and not target.is_symlink():
        _probe_writable(target, flag)
        return target
    if target.is_symlink() or not target.is_dir():
        raise OutputError(f"{flag} {target}: exists and is {_describe(target)}; "
                          f"a {kind.name} is written as a new folder")
    if not any(target.iterdir()):
        return target
    if not overwrite:
        raise OutputError(f"{flag} {target}: exists and is not empty; not overwriting (pass "
                          f"--overwrite to replace a {kind.name} folder that ikt wrote)")
    foreign = foreign_entries(target, kind)
    if foreign:
        shown = ", ".join(foreign[:5]) + (", ..." if len(foreign) > 5 else "")
        raise OutputError(f"{flag} {target}: not replacing a folder that is not an ikt_ros "
                          f"{kind.name} ({shown}); --overwrite replaces only our own outputs")
    return target


def claim_file(path: PathLike, *, overwrite: bool, flag: str) -> Path:
    """Check that a file may be written at ``path``; call before any work.

    A missing path is free; an existing regular file needs ``overwrite``; a folder, a symlink
    or a special file is never replaced.
    """
    target = Path(path)
    if not target.exists() and not target.is_symlink():
        _probe_writable(target, flag)
        return target
    if target.is_symlink() or not target.is_file():
        raise OutputError(f"{flag} {target}: exists and is {_describe(target)}; "
                          "expected a new file name")
    if not overwrite:
        raise OutputError(f"{flag} {target}: exists already; not overwriting "
                          "(pass --overwrite to replace it)")
    return target


def staging_folder(target: PathLike) -> Path:
    """A new empty hidden folder beside ``target`` (same file system) to write into."""
    final = Path(target)
    try:
        final.parent.mkdir(parents=True, exist_ok=True)
        staged = Path(tempfile.mkdtemp(dir=final.parent, prefix=f".{final.name}.partial-"))
        os.chmod(staged, _default_mode(0o777))  # mkdtemp's 0700 would stay on the output
        return staged
    except OSError as err:
        raise OutputError(f"{final}: cannot create the output folder ({error_reason(err)})"
                          ) from err


def publish_folder(staged: Path, target: PathLike, kind: FolderKind) -> Path:
    """Move the completely written ``staged`` folder to ``target``.

    An existing ``target`` must be empty or one of our ``kind`` folders (checked again here, so
    library callers get the same protection as the commands); it is renamed aside first and
    removed only once ``staged`` is in place. ``staged`` is removed on any failure.
    """
    final = Path(target)
    old: Path | None = None
    try:
        if final.exists() or final.is_symlink():
            claim_folder(final, kind, overwrite=True, flag="output")
            old = Path(tempfile.mkdtemp(dir=final.parent, prefix=f".{final.name}.old-"))
            os.replace(final, old / "content")
        os.replace(staged, final)
    except OSError as err:
        if old is not None and not final.exists():
            os.replace(old / "content", final)
        shutil.rmtree(staged, ignore_errors=True)
        raise OutputError(f"{final}: cannot write the {kind.name} ({error_reason(err)})"
                          ) from err
    except BaseException:
        shutil.rmtree(staged, ignore_errors=True)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
    return final


def write_folder(target: PathLike, files: Mapping[str, bytes], kind: FolderKind) -> Path:
    """Write ``files`` (name -> content) as the ``kind`` folder ``target``, whole or not at all.

    The files go into a :func:`staging_folder` first, then :func:`publish_folder` moves it into
    place (replacing only an empty folder or one of ours).
    """
    staged = staging_folder(target)
    try:
        for name, data in files.items():
            (staged / name).write_bytes(data)
    except OSError as err:
        shutil.rmtree(staged, ignore_errors=True)
        raise OutputError(f"{target}: cannot write the {kind.name} ({error_reason(err)})"
                          ) from err
    except BaseException:
        shutil.rmtree(staged, ignore_errors=True)
        raise
    return publish_folder(staged, target, kind)


@contextlib.contextmanager
def atomic_file(path: PathLike, *, binary: bool = False) -> Iterator[IO[Any]]:
    """Write ``path`` whole or not at all: a temporary name beside it, renamed at the end.

    On an exception (including Ctrl-C) inside the block, the temporary file is removed and an
    existing ``path`` is left as it was.
    """
    final = Path(path)
    try:
        fd, tmp = tempfile.mkstemp(dir=final.parent, prefix=f".{final.name}.partial-")
        os.chmod(tmp, _default_mode(0o666))  # mkstemp's 0600 would stay on the output
    except OSError as err:
        raise OutputError(f"{final}: cannot write ({error_reason(err)})") from err
    try:
        handle = os.fdopen(fd, "wb") if binary else os.fdopen(fd, "w", encoding="utf-8")
        with handle as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, final)
    except OSError as err:
        Path(tmp).unlink(missing_ok=True)
        raise OutputError(f"{final}: cannot write ({error_reason(err)})") from err
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_file_atomic(path: PathLike, payload: bytes | str) -> Path:
    """Write ``payload`` (text is UTF-8) to ``path`` with :func:`atomic_file`."""
    with atomic_file(path, binary=isinstance(payload, bytes)) as fh:
        fh.write(payload)
    return Path(path)


@contextlib.contextmanager
def staged_path(path: PathLike, *, flag: str = "output") -> Iterator[Path]:
    """A path to write ``path``'s content at (file or folder); moved into place at the end.

    The yielded path does not exist yet; it lies in a hidden staging folder beside ``path``.
    When the block ends without an error, what was written there replaces nothing: ``path``
    must still be free (:class:`OutputError` otherwise) and is renamed into place atomically.
    On any exception (Ctrl-C included) the staging folder is removed and ``path`` is untouched:
    an interrupted run leaves no output, never one that looks complete. An ``OSError`` raised
    in the block (a full disk while writing), also one a writer wrapped in its own error,
    becomes :class:`OutputError` naming ``path``, not the staging name.
    """
    final = Path(path)
    staging = staging_folder(final)
    staged = staging / final.name
    try:
        try:
            yield staged
        except (OSError, IktError) as err:  # the writer hit a full disk, a size limit, ...
            cause = err if isinstance(err, OSError) else err.__cause__
            if not isinstance(cause, OSError) or isinstance(err, OutputError):
                raise
            raise OutputError(f"{flag} {final}: cannot write ({error_reason(cause)}); nothing "
                              "was written") from err
        if not (staged.exists() or staged.is_symlink()):
            raise OutputError(f"{flag} {final}: nothing was written")
        if final.exists() or final.is_symlink():
            raise OutputError(f"{flag} {final}: appeared while this command ran; not replacing "
                              "it")
        os.replace(staged, final)
    except OSError as err:
        raise OutputError(f"{flag} {final}: cannot write ({error_reason(err)})") from err
    finally:
        shutil.rmtree(staging, ignore_errors=True)


PLOT_SUFFIXES = (".png", ".pdf", ".svg", ".jpg", ".jpeg", ".eps", ".ps", ".tif", ".tiff")
"""Figure formats ``--plot`` accepts (written by matplotlib's Agg, PDF, SVG and PS back ends)."""


def check_plot_suffix(path: PathLike, flag: str = "--plot") -> Path:
    """``path`` if its extension is a figure format we can write, else :class:`OutputError`."""
    target = Path(path)
    if target.suffix.lower() not in PLOT_SUFFIXES:
        raise OutputError(f"{flag} {target}: unknown figure format {target.suffix or '(none)'!r}"
                          f"; use one of {', '.join(PLOT_SUFFIXES)}")
    return target


def save_figure(fig: Any, path: PathLike) -> Path:
    """Save a matplotlib figure to ``path`` whole or not at all (format from the suffix)."""
    target = check_plot_suffix(path, "figure")
    with atomic_file(target, binary=True) as fh:
        fig.savefig(fh, format=target.suffix.lower().lstrip("."))
    return target


def json_report(doc: Any, *, reason: str = "not computable") -> str:
    """``doc`` as strict JSON text (RFC 8259: no ``NaN`` / ``Infinity`` tokens).

    Every non-finite number becomes ``null``, and the document says why: a top-level
    ``"null_values"`` entry lists the key paths (the first 50) with ``reason``.
    """
    nulls: list[str] = []

    def clean(value: Any, path: str) -> Any:
        if isinstance(value, float) and not math.isfinite(value):
            nulls.append(path or "(top level)")
            return None
        if isinstance(value, Mapping):
            return {str(k): clean(v, f"{path}.{k}" if path else str(k)) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [clean(v, f"{path}[{i}]") for i, v in enumerate(value)]
        return value

    cleaned = clean(doc, "")
    if nulls and isinstance(cleaned, dict):
        cleaned["null_values"] = {"reason": reason, "count": len(nulls), "paths": nulls[:50]}
    return json.dumps(cleaned, indent=1, allow_nan=False) + "\n"
