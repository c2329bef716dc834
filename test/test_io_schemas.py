"""Typestores: ROS 2 Jazzy / ROS 1 Noetic plus ikt_ros_msgs and audio_common_msgs."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

from ikt_ros.errors import ConfigError, MessageError
from ikt_ros.io import schemas

REPO = Path(__file__).resolve().parents[1]

OUR_TYPES = [
    "ikt_ros_msgs/msg/BehaviorEvent",
    "ikt_ros_msgs/msg/ModalityFeatures",
    "ikt_ros_msgs/msg/ObjectBelief",
    "ikt_ros_msgs/msg/PropertyEstimate",
    "ikt_ros_msgs/msg/PropertyPrediction",
    "ikt_ros_msgs/msg/TrialFeatures",
    "ikt_ros_msgs/srv/PredictProperties_Request",
    "ikt_ros_msgs/srv/PredictProperties_Response",
    "audio_common_msgs/msg/AudioData",
    "audio_common_msgs/msg/AudioDataStamped",
    "audio_common_msgs/msg/AudioInfo",
]


@pytest.mark.parametrize("name", OUR_TYPES)
def test_extra_types_in_both_stores(name: str) -> None:
    assert name in schemas.typestore().fielddefs
    assert name in schemas.ros1_typestore().fielddefs


def test_every_msg_file_is_registered() -> None:
    names = {f"ikt_ros_msgs/msg/{p.stem}" for p in (REPO / "msg_schemas" / "msg").glob("*.msg")}
    assert names <= set(schemas.typestore().fielddefs)


def test_every_interface_file_is_in_cmakelists() -> None:
    """rosidl generates only what CMakeLists.txt names: a forgotten file is missing under ROS."""
    text = (REPO / "msg_schemas" / "CMakeLists.txt").read_text(encoding="utf-8")
    listed = set(re.findall(r'"((?:msg|srv)/\w+\.(?:msg|srv))"', text))
    files = {f"{p.parent.name}/{p.name}" for kind in ("msg", "srv")
             for p in (REPO / "msg_schemas" / kind).glob(f"*.{kind}")}
    assert listed == files


def test_field_names_follow_the_msg_files() -> None:
    fields = [f for f, _ in schemas.typestore().fielddefs["ikt_ros_msgs/msg/BehaviorEvent"][1]]
    assert fields == ["header", "robot", "behavior", "object_label", "trial", "phase", "object_id"]
    cls = schemas.msg_class("ikt_ros_msgs/msg/BehaviorEvent")
    assert (cls.START, cls.END, cls.ABORT) == (0, 1, 2)
    info = [f for f, _ in schemas.typestore().fielddefs["audio_common_msgs/msg/AudioInfo"][1]]
    assert info == ["channels", "sample_rate", "sample_format", "bitrate", "coding_format"]
    request = schemas.msg_class("ikt_ros_msgs/srv/PredictProperties_Request")
    assert (request.GIVEN, request.LATEST, request.NAMED, request.BELIEF) == (0, 1, 2, 3)
    # fields are only ever appended: older bags and clients keep their layout
    fields = [f for f, _ in schemas.typestore().fielddefs["ikt_ros_msgs/msg/TrialFeatures"][1]]
    assert fields[-2:] == ["modalities", "object_id"]
    request_fields = [f for f, _ in schemas.typestore().fielddefs[
        "ikt_ros_msgs/srv/PredictProperties_Request"][1]]
    assert request_fields == ["mode", "features", "behavior", "trial", "object_label",
                              "object_key"]
    response = [f for f, _ in schemas.typestore().fielddefs[
        "ikt_ros_msgs/srv/PredictProperties_Response"][1]]
    assert response == ["success", "message", "prediction", "belief"]


def test_msg_class_normalises_and_refuses_unknown() -> None:
    joint_state = schemas.msg_class("sensor_msgs/msg/JointState")
    assert schemas.msg_class("sensor_msgs/JointState") is joint_state
    with pytest.raises(MessageError, match="no_such_msgs/msg/Thing"):
        schemas.msg_class("no_such_msgs/msg/Thing")


def test_jazzy_and_noetic_headers_differ() -> None:
    jazzy = [f for f, _ in schemas.typestore().fielddefs["std_msgs/msg/Header"][1]]
    noetic = [f for f, _ in schemas.ros1_typestore().fielddefs["std_msgs/msg/Header"][1]]
    assert jazzy == ["stamp", "frame_id"]
    assert noetic == ["seq", "stamp", "frame_id"]


def test_schema_dirs_cover_source_and_install() -> None:
    dirs = schemas.schema_dirs()
    assert REPO / "msg_schemas" in dirs
    assert Path(sys.prefix) / "share" / "ikt_ros" / "msg_schemas" in dirs
    assert schemas.schema_dir() == REPO / "msg_schemas"


def test_schema_dir_env_override_and_missing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_path / "msg").mkdir()
    (tmp_path / "msg" / "Thing.msg").write_text("int32 x\n")
    monkeypatch.setenv(schemas.SCHEMA_DIR_ENV, str(tmp_path))
    assert schemas.schema_dir() == tmp_path
    empty = tmp_path / "empty"
    empty.mkdir()
    monkeypatch.setenv(schemas.SCHEMA_DIR_ENV, str(empty))
    monkeypatch.setattr(schemas, "__file__", str(empty / "x" / "y" / "schemas.py"))
    monkeypatch.setattr(schemas.sys, "prefix", str(empty))
    with pytest.raises(ConfigError, match="cannot find the ikt_ros_msgs"):
        schemas.schema_dir()


def test_srv_split_needs_one_separator(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="exactly one '---'"):
        schemas._split_srv("int32 a\n", tmp_path / "Bad.srv")
    request, response = schemas._split_srv("int32 a\n---\nbool ok\n", tmp_path / "Ok.srv")
    assert request == "int32 a\n"
    assert response == "bool ok\n"


def test_type_closure_follows_nested_sequences() -> None:
    name = "ikt_ros_msgs/srv/PredictProperties_Request"
    closure = schemas.type_closure(schemas.typestore(), name)
    assert {
        "ikt_ros_msgs/msg/TrialFeatures",
        "ikt_ros_msgs/msg/ModalityFeatures",
        "std_msgs/msg/Header",
        "builtin_interfaces/msg/Time",
    } <= set(closure)
