"""``ikt_ros_msgs`` <-> records: TrialFeatures and PropertyPrediction, duck-typed like io.convert.

::

    trial_features_msg(features, config, lookup=...)   # records.TrialFeatures -> msg
    trial_features_from_msg(msg) -> ReceivedFeatures   # msg -> record + hash + methods (checked)
    prediction_msg(prediction, lookup=...)             # records.Prediction -> PropertyPrediction
    prediction_from_msg(msg) -> Prediction
    prediction_to_dict(prediction) -> dict             # the JSON line of ``ikt replay``
    belief_msg(report, gain_unit=..., lookup=...)      # belief.BeliefReport -> ObjectBelief
    belief_from_msg(msg) -> BeliefReport               # (its .to_dict(): ``--beliefs`` line)

A modality's features travel as ``ModalityFeatures``: ``shape`` ``[bins, channels]`` (audio:
time bins x frequency bins; effort: time bins x joints; force: time bins x axes), ``data`` the
row-major float32 values (the flat, time-major feature vector of :mod:`ikt_ros.features`), and
``method`` naming the computation (:data:`METHODS`). ``trial_features_from_msg`` raises
:class:`MessageError` naming the field when the message is malformed: a modality without a name
or listed twice, a shape whose product is not the number of values, NaN/Inf values.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ikt_ros.belief.report import BeliefReport
from ikt_ros.config import FeatureConfig
from ikt_ros.errors import MessageError
from ikt_ros.io import convert, schemas
from ikt_ros.io.convert import MsgLookup
from ikt_ros.records import MODALITIES, F64Array, Prediction, PropertyEstimate, TrialFeatures
from ikt_ros.runtime.messages import primitive_sequence

__all__ = [
    "METHODS",
    "ReceivedFeatures",
    "belief_from_msg",
    "belief_msg",
    "modality_shape",
    "prediction_from_msg",
    "prediction_msg",
    "prediction_to_dict",
    "trial_features_from_msg",
    "trial_features_msg",
]

METHODS: dict[str, str] = {
    "audio": "logmel-histogram",
    "effort": "temporal-bin-mean",
    "force": "temporal-bin-mean",
}
"""How each modality's features are computed (``ModalityFeatures.method``)."""


def modality_shape(config: FeatureConfig, modality: str) -> tuple[int, int]:
    """``(bins, channels)`` of one modality's features under ``config``."""
    if modality == "audio":
        return config.audio.n_time_bins, config.audio.n_freq_bins
    if modality == "effort":
        return config.haptic.n_time_bins, len(config.joints)
    if modality == "force":
        return config.haptic.n_time_bins, len(config.force_axes)
    raise MessageError(f"unknown modality {modality!r} (known: {', '.join(MODALITIES)})")


def trial_features_msg(
    features: TrialFeatures,
    config: FeatureConfig,
    *,
    frame_id: str = "",
    lookup: MsgLookup = schemas.msg_class,
    config_hash: str | None = None,
) -> Any:
    """:class:`TrialFeatures` -> ``ikt_ros_msgs/TrialFeatures`` (header stamp = END).

    ``config_hash``: ``config.config_hash()``, when the caller keeps it (it is recomputed
    otherwise)."""
    modality_cls = lookup("ikt_ros_msgs/msg/ModalityFeatures")
    entries = []
    for name in [m for m in MODALITIES if m in features.features] + sorted(
            set(features.features) - set(MODALITIES)):
        vector = np.asarray(features.features[name], dtype=np.float64).reshape(-1)
        shape = modality_shape(config, name) if name in METHODS else (vector.size,)
        if int(np.prod(shape)) != vector.size:
            shape = (vector.size,)
        entries.append(modality_cls(
            name=name,
            shape=primitive_sequence(modality_cls, shape, "uint32"),
            data=primitive_sequence(modality_cls, vector, "float32"),
            method=METHODS.get(name, ""),
        ))
    return lookup("ikt_ros_msgs/msg/TrialFeatures")(
        header=convert.header_msg(features.end_ns, frame_id, lookup),
        robot=features.robot,
        behavior=features.behavior,
        object_label=features.object_label,
        trial=int(features.trial),
        start=convert.time_msg(features.start_ns, lookup),
        end=convert.time_msg(features.end_ns, lookup),
        feature_config_hash=config.config_hash() if config_hash is None else config_hash,
        modalities=entries,
        object_id=features.object_id,
    )


@dataclass(frozen=True)
class ReceivedFeatures:
    """A checked ``TrialFeatures`` message: the record, its hash, methods and shapes."""

    features: TrialFeatures
    config_hash: str
    methods: Mapping[str, str]
    shapes: Mapping[str, tuple[int, ...]]


def _modality(entry: Any, index: int) -> tuple[str, F64Array, tuple[int, ...], str]:
    where = f"TrialFeatures.modalities[{index}]"
    name = getattr(entry, "name", None)
    if not isinstance(name, str) or not name:
        raise MessageError(f"{where}.name: expected a modality name (audio, effort, force)")
    where = f"TrialFeatures.modalities[{index}] ({name})"
    try:
        shape = tuple(int(v) for v in np.asarray(entry.shape, dtype=np.int64).reshape(-1))
        data = np.asarray(entry.data, dtype=np.float64).reshape(-1)
    except AttributeError as err:
        raise MessageError(f"{where}: missing field ({err})") from None
    except (TypeError, ValueError):
        raise MessageError(f"{where}: shape and data must be numeric sequences") from None
    if not shape or any(n < 1 for n in shape):
        raise MessageError(f"{where}.shape: expected positive sizes, got {list(shape)}")
    if int(np.prod(shape)) != data.size:
        raise MessageError(f"{where}: shape {list(shape)} holds {int(np.prod(shape))} values, "
                           f"data has {data.size}")
    bad = int((~np.isfinite(data)).sum())
    if bad:
        raise MessageError(f"{where}.data: {bad} NaN/Inf values")
    return name, data, shape, str(getattr(entry, "method", ""))


def trial_features_from_msg(msg: Any) -> ReceivedFeatures:
    """``ikt_ros_msgs/TrialFeatures`` -> :class:`ReceivedFeatures` (see the module docstring)."""
    try:
        modalities = list(msg.modalities)
        start = convert.stamp_to_ns(msg.start, "TrialFeatures.start")
        end = convert.stamp_to_ns(msg.end, "TrialFeatures.end")
        robot, behavior = str(msg.robot), str(msg.behavior)
        label, trial = str(msg.object_label), int(msg.trial)
        config_hash = str(msg.feature_config_hash)
        # Messages recorded before the field existed decode with their own definition, without it.
        object_id = str(getattr(msg, "object_id", "") or "")
    except AttributeError as err:
        raise MessageError(f"TrialFeatures: missing field ({err})") from None
    vectors: dict[str, F64Array] = {}
    methods: dict[str, str] = {}
    shapes: dict[str, tuple[int, ...]] = {}
    for i, entry in enumerate(modalities):
        name, data, shape, method = _modality(entry, i)
        if name in vectors:
            raise MessageError(f"TrialFeatures.modalities: {name!r} listed twice")
        data.setflags(write=False)
        vectors[name], shapes[name], methods[name] = data, shape, method
    record = TrialFeatures(robot=robot, behavior=behavior, object_label=label, trial=trial,
                           start_ns=start, end_ns=end, features=vectors, object_id=object_id)
    return ReceivedFeatures(record, config_hash, methods, shapes)


def _estimate_msgs(properties: Mapping[str, PropertyEstimate], lookup: MsgLookup) -> list[Any]:
    estimate_cls = lookup("ikt_ros_msgs/msg/PropertyEstimate")
    return [
        estimate_cls(
            property=name,
            label=est.label,
            probability=float(est.probability),
            classes=list(est.classes),
            probabilities=primitive_sequence(estimate_cls, est.probabilities, "float32"),
            low_confidence=bool(est.low_confidence),
        )
        for name, est in properties.items()
    ]


def _estimates_from(msgs: Any) -> dict[str, PropertyEstimate]:
    return {
        str(est.property): PropertyEstimate(
            label=str(est.label),
            probability=float(est.probability),
            classes=tuple(str(c) for c in est.classes),
            probabilities=tuple(float(p) for p in est.probabilities),
            low_confidence=bool(est.low_confidence),
        )
        for est in msgs
    }


def belief_msg(
    report: BeliefReport, *, gain_unit: str = "", frame_id: str = "",
    lookup: MsgLookup = schemas.msg_class,
) -> Any:
    """:class:`~ikt_ros.belief.BeliefReport` -> ``ikt_ros_msgs/ObjectBelief`` (stamp: the
    latest trial's END; ``next_behavior`` empty when ``done``)."""
    return lookup("ikt_ros_msgs/msg/ObjectBelief")(
        header=convert.header_msg(report.stamp_ns, frame_id, lookup),
        robot=report.robot,
        object_key=report.object_key,
        object_label=report.object_label,
        behaviors=list(report.behaviors),
        properties=_estimate_msgs(report.properties, lookup),
        next_behavior=report.next_behavior or "",
        # NaN is a valid float32 under rclpy too: the generated setters check
        # ``not (v < -3.4e38 or v > 3.4e38)``, which NaN passes (rosidl_generator_py _msg.py.em)
        expected_gain=float(report.expected_gain),
        gain_unit=gain_unit,
        done=bool(report.done),
    )


def belief_from_msg(msg: Any) -> BeliefReport:
    """``ikt_ros_msgs/ObjectBelief`` -> :class:`~ikt_ros.belief.BeliefReport`."""
    return BeliefReport(
        stamp_ns=convert.header_ns(msg),
        robot=str(msg.robot),
        object_key=str(msg.object_key),
        object_label=str(msg.object_label),
        behaviors=tuple(str(b) for b in msg.behaviors),
        properties=_estimates_from(msg.properties),
        next_behavior=str(msg.next_behavior) or None,
        expected_gain=float(msg.expected_gain),
        done=bool(msg.done),
    )


def prediction_msg(
    prediction: Prediction, *, frame_id: str = "", lookup: MsgLookup = schemas.msg_class
) -> Any:
    """:class:`Prediction` -> ``ikt_ros_msgs/PropertyPrediction`` (stamp = ``stamp_ns``)."""
    estimates = _estimate_msgs(prediction.properties, lookup)
    return lookup("ikt_ros_msgs/msg/PropertyPrediction")(
        header=convert.header_msg(prediction.stamp_ns, frame_id, lookup),
        robot=prediction.robot,
        behavior=prediction.behavior,
        contexts=list(prediction.contexts),
        trial=int(prediction.trial),
        object_label=prediction.object_label,
        properties=estimates,
        low_confidence=any(e.low_confidence for e in prediction.properties.values()),
    )


def prediction_from_msg(msg: Any) -> Prediction:
    """``ikt_ros_msgs/PropertyPrediction`` -> :class:`Prediction`."""
    properties = _estimates_from(msg.properties)
    return Prediction(
        robot=str(msg.robot),
        behavior=str(msg.behavior),
        trial=int(msg.trial),
        object_label=str(msg.object_label),
        stamp_ns=convert.header_ns(msg),
        contexts=tuple(str(c) for c in msg.contexts),
        properties=properties,
    )


def prediction_to_dict(prediction: Prediction) -> dict[str, Any]:
    """The JSON form: stamp_ns, robot, behavior, trial, object (label or None), contexts, ..."""
    return {
        "stamp_ns": int(prediction.stamp_ns),
        "robot": prediction.robot,
        "behavior": prediction.behavior,
        "trial": int(prediction.trial),
        "object": prediction.object_label or None,
        "contexts": list(prediction.contexts),
        "low_confidence": any(e.low_confidence for e in prediction.properties.values()),
        "predictions": {
            name: {
                "label": est.label,
                "probability": round(float(est.probability), 6),
                "classes": list(est.classes),
                "probabilities": [round(float(p), 6) for p in est.probabilities],
                "low_confidence": bool(est.low_confidence),
            }
            for name, est in prediction.properties.items()
        },
    }
