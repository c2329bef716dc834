"""Message and service classes from one lookup: rclpy's generated classes or rosbags' classes.

::

    get_message("sensor_msgs/msg/JointState")          # class (build it with keywords)
    get_service("ikt_ros_msgs/srv/PredictProperties")  # .Request / .Response classes
    ros_available()                                    # rclpy + rosidl_runtime_py importable?
    new_message(cls)                                   # every field at its default
    primitive_sequence(cls, values, "float32")         # what a primitive array field takes

The backend is ``"rclpy"`` when ROS 2 is importable (a sourced Jazzy workspace), else
``"offline"`` (the rosbags typestore of :mod:`ikt_ros.io.schemas`). ``IKT_ROS_BACKEND=offline``
forces the offline classes, ``IKT_ROS_BACKEND=rclpy`` insists on ROS (a :class:`ConfigError` when
it is missing). Nodes do not call these module functions: they ask their node
(``self.get_message``), whose backend is fixed by the host that runs it, so the offline host
works the same on a machine with ROS installed.

Both kinds of class have the same field names, so :mod:`ikt_ros.io.convert` reads either. They
differ in how primitive arrays are stored (rclpy: ``array.array``; rosbags: numpy arrays) and in
whether a class can be built without arguments (rclpy: yes; rosbags: every field is required):
:func:`primitive_sequence` and :func:`new_message` hide both differences.

Nothing here imports ROS at module import time; the rclpy lookup imports ``rosidl_runtime_py``
when it is first asked for a class.
"""

from __future__ import annotations

import array
import functools
import importlib.util
import os
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from ikt_ros.errors import ConfigError, MessageError
from ikt_ros.io import schemas

__all__ = [
    "BACKEND_ENV",
    "Backend",
    "ServiceType",
    "default_backend",
    "get_message",
    "get_service",
    "is_rclpy_class",
    "msgtype_of",
    "new_message",
    "primitive_sequence",
    "ros_available",
]

Backend = Literal["offline", "rclpy"]
BACKEND_ENV = "IKT_ROS_BACKEND"
"""Environment variable choosing the backend: ``auto`` (default), ``offline`` or ``rclpy``."""

_DTYPES: dict[str, str] = {
    "bool": "bool",
    "byte": "uint8",
    "octet": "uint8",
    "char": "uint8",
    "uint8": "uint8",
    "int8": "int8",
    "uint16": "uint16",
    "int16": "int16",
    "uint32": "uint32",
    "int32": "int32",
    "uint64": "uint64",
    "int64": "int64",
    "float32": "float32",
    "float64": "float64",
}
"""numpy dtype of each ROS primitive (rosbags stores primitive arrays as numpy arrays)."""

_TYPECODES: dict[str, str] = {
    "uint8": "B", "int8": "b", "uint16": "H", "int16": "h", "uint32": "I", "int32": "i",
    "uint64": "Q", "int64": "q", "float32": "f", "float64": "d",
}
"""``array.array`` typecode of each primitive (rclpy stores primitive arrays that way)."""


@functools.cache
def ros_available() -> bool:
    """Whether rclpy and rosidl_runtime_py can be imported (honours ``IKT_ROS_BACKEND``)."""
    choice = os.environ.get(BACKEND_ENV, "auto").strip().lower() or "auto"
    if choice not in ("auto", "offline", "rclpy"):
        raise ConfigError(f"{BACKEND_ENV}={choice!r}: expected auto, offline or rclpy")
    if choice == "offline":
        return False
    try:
        found = all(importlib.util.find_spec(m) is not None
                    for m in ("rclpy", "rosidl_runtime_py"))
    except (ImportError, ValueError):  # a broken or blocked installation counts as absent
        found = False
    if choice == "rclpy" and not found:
        raise ConfigError(f"{BACKEND_ENV}=rclpy, but rclpy is not importable; "
                          "source /opt/ros/jazzy/setup.bash first")
    return found


def default_backend() -> Backend:
    """``"rclpy"`` when ROS 2 is importable, else ``"offline"``."""
    return "rclpy" if ros_available() else "offline"


def _normalise(name: str, kind: str) -> str:
    """``pkg/Name`` -> ``pkg/<kind>/Name``; other forms pass through."""
    parts = name.strip().split("/")
    if len(parts) == 2:
        return f"{parts[0]}/{kind}/{parts[1]}"
    return name.strip()


def get_message(name: str, backend: Backend | None = None) -> type[Any]:
    """The message class of ``name`` (``pkg/msg/Name`` or ``pkg/Name``) for ``backend``.

    Raises :class:`MessageError` for a type the backend does not know.
    """
    key = _normalise(name, "msg")
    if (backend or default_backend()) == "rclpy":
        return _ros_interface(key)
    return schemas.msg_class(key)


@dataclass(frozen=True)
class ServiceType:
    """An offline service type: its name and its request and response message classes."""

    name: str
    Request: type[Any]  # the attribute names of rclpy's service classes
    Response: type[Any]


def get_service(name: str, backend: Backend | None = None) -> Any:
    """The service type of ``name`` (``pkg/srv/Name``): it has ``.Request`` and ``.Response``.

    rclpy's generated service class under ROS, a :class:`ServiceType` offline.
    """
    key = _normalise(name, "srv")
    if (backend or default_backend()) == "rclpy":
        return _ros_interface(key)
    return ServiceType(key, schemas.msg_class(f"{key}_Request"),
                       schemas.msg_class(f"{key}_Response"))


def _ros_interface(key: str) -> type[Any]:
    """The generated rclpy class of ``pkg/msg/Name`` or ``pkg/srv/Name``."""
    try:
        from rosidl_runtime_py import utilities
    except ImportError as err:
        raise ConfigError("rosidl_runtime_py is not importable; source a ROS 2 workspace "
                          f"(looking up {key})") from err
    finder = utilities.get_service if "/srv/" in key else utilities.get_message
    try:
        return finder(key)  # type: ignore[no-any-return]
    except (AttributeError, ImportError, ValueError) as err:
        raise MessageError(f"interface {key!r} is not available in the sourced ROS workspace "
                           f"({err}); build and source the package that defines it") from err


# -- building messages -------------------------------------------------------------------------


def is_rclpy_class(cls: type[Any]) -> bool:
    """Whether ``cls`` is a generated rclpy message class (rather than a rosbags one)."""
    return hasattr(cls, "get_fields_and_field_types")


def msgtype_of(cls_or_msg: Any) -> str:
    """The ``pkg/msg/Name`` of a message class or instance of either backend ('' if unknown)."""
    cls = cls_or_msg if isinstance(cls_or_msg, type) else type(cls_or_msg)
    name = getattr(cls, "__msgtype__", None)
    if isinstance(name, str):
        return name
    module = getattr(cls, "__module__", "")  # rclpy: <pkg>.msg._<name>
    parts = module.split(".")
    if len(parts) >= 2 and parts[1] in ("msg", "srv"):
        return f"{parts[0]}/{parts[1]}/{cls.__name__}"
    return ""


def primitive_sequence(cls: type[Any], values: npt.ArrayLike, primitive: str) -> Any:
    """``values`` as a primitive array field of a message of class ``cls`` takes it.

    rclpy classes take ``array.array`` (typecode from ``primitive``, e.g. ``"float32"``), rosbags
    classes numpy arrays of the matching dtype.
    """
    dtype = _DTYPES[primitive]
    data = np.ascontiguousarray(np.asarray(values, dtype=dtype).reshape(-1))
    if is_rclpy_class(cls):
        return array.array(_TYPECODES[dtype], data.tobytes())
    return data


def new_message(cls: type[Any]) -> Any:
    """An instance of ``cls`` with every field at its ROS default (0, '', False, empty arrays).

    rclpy classes build their own defaults; rosbags classes are built from the field definitions
    of :func:`ikt_ros.io.schemas.typestore`.
    """
    if is_rclpy_class(cls):
        return cls()
    name = msgtype_of(cls)
    if not name:
        raise MessageError(f"{cls!r} is not a message class")
    return _default_of(name)


def _default_of(name: str) -> Any:
    store = schemas.typestore()
    try:
        _, fields = store.fielddefs[name]
    except KeyError:
        raise MessageError(f"unknown message type {name!r}") from None
    values = {fname: _default_field(desc) for fname, desc in fields}
    return store.types[name](**values)


def _default_field(desc: Any) -> Any:
    from rosbags.interfaces import Nodetype

    nodetype, rest = desc
    if nodetype == Nodetype.BASE:
        return _default_base(rest[0])
    if nodetype == Nodetype.NAME:
        return _default_of(str(rest))
    (inner_type, inner), length = rest
    if inner_type == Nodetype.BASE and inner[0] in _DTYPES:
        size = length if nodetype == Nodetype.ARRAY else 0
        return np.zeros(size, dtype=_DTYPES[inner[0]])
    if nodetype == Nodetype.ARRAY:
        return [_default_field((inner_type, inner)) for _ in range(length)]
    return []


def _default_base(primitive: str) -> Any:
    if primitive in ("string", "wstring"):
        return ""
    if primitive == "bool":
        return False
    if primitive.startswith("float"):
        return 0.0
    return 0
