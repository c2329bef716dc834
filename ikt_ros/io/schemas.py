"""Message types for reading and writing bags without a ROS installation.

Two rosbags typestores, built once per process and cached:

- :func:`typestore` -- ROS 2 Jazzy (``Stores.ROS2_JAZZY``), used to write rosbag2 bags and to
  read bags whose topics carry no embedded message definitions;
- :func:`ros1_typestore` -- ROS 1 Noetic (``Stores.ROS1_NOETIC``; ``std_msgs/Header`` with
  ``seq``), the default for ROS 1 ``.bag`` files and for writing them in tests.

Both get the same extra types:

- ``ikt_ros_msgs``: parsed from the ``.msg`` / ``.srv`` files of the interface package (see
  :func:`schema_dir`; nothing is embedded here). A service ``Foo.srv`` is registered as its two
  messages ``ikt_ros_msgs/srv/Foo_Request`` and ``ikt_ros_msgs/srv/Foo_Response``.
- ``audio_common_msgs`` (``AudioData``, ``AudioDataStamped``, ``AudioInfo``) as shipped for Jazzy
  by ros-drivers/audio_common; these are not in the rosbags stores, so their (short) definitions
  live in :data:`AUDIO_COMMON_MSGS`.

Public API::

    typestore() -> Typestore                 # ROS 2 Jazzy + ikt_ros_msgs + audio_common_msgs
    ros1_typestore() -> Typestore            # ROS 1 Noetic + the same
    msg_class(name: str) -> type             # e.g. msg_class('sensor_msgs/msg/JointState')
    schema_dir() -> Path                     # the msg_schemas/ folder in use
    extra_types() -> Typesdict               # the parsed extra definitions
    type_closure(store, name) -> Typesdict   # a type and every type it refers to
    bag_typestore(key, is2) -> (Typestore, warnings)   # the types embedded in a bag (cached)
    legacy_typestore(msgtype, is2) -> Typestore | None # msgtype before fields were appended

Type names are always the normalised ROS 2 form ``pkg/msg/Name`` (``pkg/srv/Name_Request``).
"""

from __future__ import annotations

import functools
import os
import re
import sys
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rosbags.interfaces import MessageDefinitionFormat, Nodetype
from rosbags.typesys import (
    Stores,
    TypesysError,
    get_types_from_idl,
    get_types_from_msg,
    get_typestore,
)

from ikt_ros.errors import ConfigError, MessageError, error_reason

if TYPE_CHECKING:
    from rosbags.interfaces.typing import Typesdict
    from rosbags.typesys.store import Typestore

MSG_PACKAGE = "ikt_ros_msgs"
"""Name of the interface package defined in ``msg_schemas/``."""

SCHEMA_DIR_ENV = "IKT_MSG_SCHEMAS"
"""Environment variable that, when set, names the ``msg_schemas`` folder to use."""

AUDIO_COMMON_MSGS: dict[str, str] = {
    "audio_common_msgs/msg/AudioData": "uint8[] data\n",
    "audio_common_msgs/msg/AudioDataStamped": (
        "std_msgs/Header header\naudio_common_msgs/AudioData audio\n"
    ),
    "audio_common_msgs/msg/AudioInfo": (
        "uint8 channels\n"
        "uint32 sample_rate\n"
        "string sample_format\n"
        "uint32 bitrate\n"
        "string coding_format\n"
    ),
}
"""The audio_common_msgs definitions (ROS 2 Jazzy, ros-drivers/audio_common), by type name."""


def schema_dirs() -> list[Path]:
    """Candidate ``msg_schemas`` folders, in lookup order.

    ``$IKT_MSG_SCHEMAS``; the source tree (``<repo>/msg_schemas``); the ``ikt_ros`` share folder
    of this Python prefix (``setup.py`` installs it there); the ``ikt_ros`` and ``ikt_ros_msgs``
    share folders known to a sourced ROS workspace.
    """
    dirs: list[Path] = []
    if env := os.environ.get(SCHEMA_DIR_ENV):
        dirs.append(Path(env))
    dirs.append(Path(__file__).resolve().parents[2] / "msg_schemas")
    dirs.append(Path(sys.prefix) / "share" / "ikt_ros" / "msg_schemas")
    try:  # A sourced ROS workspace: ament's index knows the share folders.
        from ament_index_python.packages import get_package_share_directory

        dirs.append(Path(get_package_share_directory("ikt_ros")) / "msg_schemas")
        dirs.append(Path(get_package_share_directory(MSG_PACKAGE)))
    except Exception:  # noqa: BLE001 - ament is optional; any failure means "not installed"
        pass
    return dirs


def schema_dir() -> Path:
    """The first folder of :func:`schema_dirs` that holds ``msg/*.msg`` files.

    Raises :class:`ConfigError` listing every folder searched when none does.
    """
    candidates = schema_dirs()
    for folder in candidates:
        if any((folder / "msg").glob("*.msg")):
            return folder
    searched = ", ".join(str(d) for d in candidates)
    raise ConfigError(
        f"cannot find the {MSG_PACKAGE} message definitions (msg/*.msg) in: {searched}; "
        f"install ikt_ros or set {SCHEMA_DIR_ENV}"
    )


def _parse(text: str, name: str, where: Path | str) -> Typesdict:
    """Parse one ``.msg`` text registered under ``name`` (``pkg/msg/Name`` or ``pkg/srv/...``)."""
    package, _, short = name.split("/")
    try:
        # The msg parser only knows "pkg/msg/Name"; relative field types resolve to pkg/msg/...
        parsed = get_types_from_msg(text, f"{package}/msg/{short}")
    except TypesysError as err:
        raise ConfigError(f"{where}: invalid message definition ({err})") from err
    ((_, definition),) = parsed.items()
    return {name: definition}


@functools.cache
def extra_types() -> Typesdict:
    """The ``ikt_ros_msgs`` and ``audio_common_msgs`` definitions, parsed, keyed by type name."""
    folder = schema_dir()
    types: Typesdict = {}
    for name, text in AUDIO_COMMON_MSGS.items():
        types.update(_parse(text, name, "audio_common_msgs"))
    for path in sorted((folder / "msg").glob("*.msg")):
        types.update(_parse(_read(path), f"{MSG_PACKAGE}/msg/{path.stem}", path))
    for path in sorted((folder / "srv").glob("*.srv")):
        request, response = _split_srv(_read(path), path)
        types.update(_parse(request, f"{MSG_PACKAGE}/srv/{path.stem}_Request", path))
        types.update(_parse(response, f"{MSG_PACKAGE}/srv/{path.stem}_Response", path))
    return types


def _read(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except OSError as err:
        raise ConfigError(f"{path}: cannot read ({err.strerror})") from err


def _split_srv(text: str, path: Path) -> tuple[str, str]:
    """Split a ``.srv`` text at its ``---`` line into request and response definitions."""
    lines = text.splitlines(keepends=True)
    cuts = [i for i, line in enumerate(lines) if line.strip() == "---"]
    if len(cuts) != 1:
        raise ConfigError(f"{path}: expected exactly one '---' line between request and response")
    cut = cuts[0]
    return "".join(lines[:cut]), "".join(lines[cut + 1 :])


def _build(store_id: Stores) -> Typestore:
    store = get_typestore(store_id)
    try:
        store.register(extra_types())
    except TypesysError as err:
        raise ConfigError(
            f"cannot register message definitions in {store_id.name}: {err}"
        ) from err
    return store


@functools.cache
def typestore() -> Typestore:
    """The ROS 2 Jazzy typestore with ``ikt_ros_msgs`` and ``audio_common_msgs`` registered."""
    return _build(Stores.ROS2_JAZZY)


@functools.cache
def ros1_typestore() -> Typestore:
    """The ROS 1 Noetic typestore with the same extra types (for ``.bag`` files)."""
    return _build(Stores.ROS1_NOETIC)


def msg_class(name: str) -> type[Any]:
    """The rosbags message class of ``name`` (e.g. ``'sensor_msgs/msg/JointState'``).

    ``pkg/Name`` (ROS 1 style) is accepted and normalised to ``pkg/msg/Name``. Construct with
    every field as a keyword: ``msg_class('std_msgs/msg/Header')(stamp=..., frame_id='')``.
    Raises :class:`MessageError` for an unknown type.
    """
    types = typestore().types
    key = name
    if key.count("/") == 1:
        package, short = key.split("/")
        key = f"{package}/msg/{short}"
    try:
        return types[key]
    except KeyError:
        raise MessageError(f"unknown message type {name!r} (not in ROS 2 Jazzy, {MSG_PACKAGE} "
                           "or audio_common_msgs)") from None


def type_closure(store: Typestore, name: str) -> Typesdict:
    """``name``'s definition in ``store`` and, recursively, those of every type it uses.

    Raises :class:`KeyError` when ``name`` or one of its field types is not in ``store``.
    """
    found: Typesdict = {}
    pending = [name]
    while pending:
        current = pending.pop()
        if current in found:
            continue
        definition = store.fielddefs[current]
        found[current] = definition
        for _, (nodetype, desc) in definition[1]:
            ref: Any = desc
            if nodetype in (Nodetype.ARRAY, Nodetype.SEQUENCE):
                ref = desc[0]
                nodetype, ref = ref
            if nodetype == Nodetype.NAME:
                pending.append(str(ref))
    return found


# -- typestores of bags ------------------------------------------------------------------------

APPENDED_FIELDS: dict[str, tuple[str, ...]] = {
    f"{MSG_PACKAGE}/msg/BehaviorEvent": ("object_id",),
    f"{MSG_PACKAGE}/msg/TrialFeatures": ("object_id",),
}
"""Fields added at the end of a type after bags had been recorded with it.

A bag that embeds its own definition decodes by that; one that holds none (or an empty one)
falls back to ours, which such old bytes do not fill: :func:`legacy_typestore` decodes them
with the definition before the fields were appended (the messages then lack the fields, and
the converters read them as empty).
"""


@functools.lru_cache(maxsize=16)
def legacy_typestore(msgtype: str, is2: bool) -> Typestore | None:
    """A typestore in which ``msgtype`` lacks its :data:`APPENDED_FIELDS` (``None``: none)."""
    appended = APPENDED_FIELDS.get(msgtype)
    if not appended:
        return None
    default = typestore() if is2 else ros1_typestore()
    types = type_closure(default, msgtype)
    consts, fields = types[msgtype]
    types[msgtype] = (consts, [f for f in fields if f[0] not in appended])
    store = get_typestore(Stores.EMPTY)
    store.register(types)
    return store



def complete_types(store: Typestore, names: Iterable[str], default: Typestore) -> None:
    """Register in ``store`` the types of ``names`` it lacks, taken from ``default``.

    Names unknown to ``default`` too are left out (their topics read as unknown).
    """
    missing: Typesdict = {}
    for name in names:
        if name in store.fielddefs:
            continue
        try:
            closure = type_closure(default, name)
        except KeyError:
            continue
        missing.update({k: v for k, v in closure.items() if k not in store.fielddefs})
    if missing:
        store.register(missing)


DefinitionKey = tuple[tuple[str, str, str, str], ...]
"""(msgtype, definition format name, definition text, type hash) of every type in a bag."""


@functools.lru_cache(maxsize=32)
def bag_typestore(key: DefinitionKey, is2: bool) -> tuple[Typestore, tuple[str, ...]]:
    """A typestore of the definitions embedded in a bag, and warnings about them.

    ``key``: one ``(msgtype, format name, definition text, type hash)`` per type of the bag
    (format ``MSG``, ``IDL`` or ``NONE``); ``is2``: rosbag2 (CDR, RIHS01 hashes) or ROS 1 (MD5).

    Like rosbags' ``AnyReader``, but service / action types (``pkg/srv/Name_Request``) keep
    their names, types without a definition come from our typestores (:func:`complete_types`),
    and a type hash that does not match its definition is a warning, not an error (the bytes are
    decoded by the definition). Cached: bags of the same types share compiled deserialisers.
    """
    types: Typesdict = {}
    warnings: list[str] = []
    digests: dict[str, str] = {}
    for msgtype, fmt, text, digest in key:
        if fmt == MessageDefinitionFormat.NONE.name or msgtype in types:
            continue
        if not text.strip():
            note = f"type {msgtype}: the bag holds an empty definition; using the built-in one"
            if note not in warnings:
                warnings.append(note)
            continue
        try:
            if fmt == MessageDefinitionFormat.MSG.name:
                if not is2:
                    text = legacy_headers(text)
                types.update(parse_msgdef(text, msgtype))
            else:
                types.update(parse_idl(text))
        except Exception as err:  # noqa: BLE001 - TypesysError and parser failures alike
            warnings.append(f"type {msgtype}: the embedded definition does not parse "
                            f"({error_reason(err)}); using the built-in one")
            continue
        if digest:
            digests[msgtype] = digest
    store = get_typestore(Stores.EMPTY)
    store.register(types)
    for msgtype, digest in digests.items():
        have = store.hash_rihs01(msgtype) if is2 else store.generate_msgdef(msgtype)[1]
        if have != digest:
            warnings.append(f"type {msgtype}: recorded hash {digest} differs from {have}")
    default = typestore() if is2 else ros1_typestore()
    complete_types(store, (k[0] for k in key), default)
    return store, tuple(warnings)


_ROSLIB_HEADER = re.compile(r"(?m)^(\s*)roslib/Header(\s)|^MSG: roslib/Header\s*$")


def legacy_headers(text: str) -> str:
    """A ROS 1 definition with the pre-Groovy ``roslib/Header`` renamed ``std_msgs/Header``.

    Old bags (ROS Electric and before, and tools that copied their definitions) name the
    header type ``roslib/Header``; its layout is that of ``std_msgs/Header`` (seq, stamp,
    frame_id), so the messages decode the same and ``msg.header`` has the usual type.
    """
    if "roslib/Header" not in text:
        return text

    def rename(match: re.Match[str]) -> str:
        if match.group(0).startswith("MSG:"):
            return "MSG: std_msgs/Header"
        return f"{match.group(1)}std_msgs/Header{match.group(2)}"

    return _ROSLIB_HEADER.sub(rename, text)


def parse_idl(text: str) -> Typesdict:
    """Parse an IDL definition, possibly several concatenated as rosbag2 stores them."""
    sep = "=" * 80 + "\n"
    if not text.startswith(f"{sep}IDL: "):
        return get_types_from_idl(text)
    types: Typesdict = {}
    for part in text.split(sep)[1:]:
        types.update(get_types_from_idl(part.split("\n", 1)[1]))
    return types


def parse_msgdef(text: str, msgtype: str) -> Typesdict:
    """Parse a ``.msg``-style definition (with its dependencies) registered as ``msgtype``."""
    package, kind, name = msgtype.split("/")
    if kind == "msg":
        return get_types_from_msg(text, msgtype)
    alias = f"{package}/msg/{name}"  # The parser only knows pkg/msg/Name.
    parsed = get_types_from_msg(text, alias)
    parsed[msgtype] = parsed.pop(alias)
    return parsed
