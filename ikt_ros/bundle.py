"""The model bundle a target robot loads: safe, versioned, checksummed, feature-checked.

A bundle is a folder::

    manifest.json      what the model is (below) and the SHA-256 of every other file
    arrays.npz         recognisers and projections as plain arrays (np.load allow_pickle=False)
    edn-<task>-<context>.safetensors   EDN weights (EDN bundles; not needed to predict)

    manifest.sha256    the SHA-256 of manifest.json (``sha256sum`` format): an edited manifest
                       is refused

``manifest.json``: ``format`` (``"ikt_ros.bundle"``), ``format_version``, ``created``,
``versions`` (ikt_ros, numpy, scipy, scikit-learn, torch), ``method``, ``correspondence``,
``classifier``, ``augment``, ``seed``, ``source_robot``, ``target_robot``, ``feature_config``
(the target's) and ``feature_config_hash``, ``source_feature_config_hash``, ``target_objects``,
``sources`` (per source robot: ``robot``, ``dataset`` path, ``dataset_sha256``,
``feature_config_hash``, the ``objects`` used and, per target context, its source ``contexts``;
several for a multi-source bundle, whose ``source_context`` keys read
``baxter/shake-audio+fetch/shake-audio``), ``files`` (name -> SHA-256) and ``tasks``: per task
(``weight``, ``content``, ``object``) its ``classes`` (the label map: class index = position)
and ``contexts``: per target context its ``source_context``, ``projection``
(``none``/``kema``), ``weight``, ``dim``, ``cv_accuracy`` and ``train_accuracy``; ``belief``:
the object belief's fitted fusion and exploration plan (``{"fusion", "plan", "statistics":
"target"|"source", "durations_from", "episodes", "temperatures_from"}``, :mod:`ikt_ros.belief`;
bundles written before it existed lack the key and get the fallback fusion and the fixed
order); ``class_support``: per task (not ``object``) the target's objects per class the bundle
knows and which classes out-of-fold evidence could test (two or more objects) or not
(:mod:`ikt_ros.gating.support`; absent from bundles written before it existed).

A ``gated`` bundle (``method: "gated"``, ``gate_methods``, ``gate_params``) stores per task
``components``: per candidate method its ``classes`` and ``contexts`` as above (arrays under
``<task>@<method>/...``), and per target context ``projection: "gated"``, the context's
combination ``weight`` and its ``gate``: ``method`` (dominant candidate or ``mix``),
``weights`` per candidate, ``why`` (in words) and the ``evidence`` it was decided from.


Loading checks, in order: the manifest matches manifest.sha256 (an integrity check, not a
signature: whoever can rewrite both files can forge a bundle), parses and has our format and
version, every listed file is a regular file inside the folder, within the size bound, and
matches its SHA-256 (hashed in chunks while read), the arrays' headers are checked before
loading (:mod:`ikt_ros.io.arrays`) and the arrays are complete. :meth:`Bundle.check_features`
refuses features computed with another feature configuration (hash mismatch).
"""

from __future__ import annotations

import datetime as _dt
import functools
import hashlib
import io
import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from ikt_ros import __version__
from ikt_ros.config import FeatureConfig
from ikt_ros.errors import BundleError, IktError, ModelError
from ikt_ros.io.arrays import load_npz, read_hashed
from ikt_ros.io.outputs import BUNDLE as BUNDLE_FOLDER
from ikt_ros.io.outputs import write_folder
from ikt_ros.recognition import CombinedRecognizer, ContextClassifier, ScalerState
from ikt_ros.records import Context, F64Array, PropertyEstimate
from ikt_ros.svm import SvmState
from ikt_ros.transfer import TransferModel, TransferOptions
from ikt_ros.versioned import checksum_line, read_versioned_json

BUNDLE_FORMAT = "ikt_ros.bundle"
BUNDLE_VERSION = 2
"""2: the manifest is covered by ``manifest.sha256`` (version 1 bundles: retrain)."""
MANIFEST = "manifest.json"
MANIFEST_SUM = "manifest.sha256"
ARRAYS = "arrays.npz"


def _sha256(payload: bytes) -> str:
    return hashlib.sha256(payload).hexdigest()


def _versions() -> dict[str, str]:
    import scipy
    import sklearn

    out = {"ikt_ros": __version__, "numpy": np.__version__, "scipy": scipy.__version__,
           "scikit-learn": sklearn.__version__}
    try:
        import torch

        out["torch"] = str(torch.__version__)
    except ImportError:  # pragma: no cover - torch is a dependency
        pass
    return out


# -- classifier <-> arrays -------------------------------------------------------------------
def _classifier_arrays(prefix: str, clf: ContextClassifier) -> dict[str, npt.NDArray[Any]]:
    if clf.scaler_ is None:
        raise ModelError(f"{prefix}: classifier is not fitted")
    out: dict[str, npt.NDArray[Any]] = {
        f"{prefix}/scaler_mean": clf.scaler_.mean,
        f"{prefix}/scaler_scale": clf.scaler_.scale,
        f"{prefix}/temperature": np.asarray(clf.temperature_),
        f"{prefix}/classes": np.asarray(clf.classes_, dtype=np.str_),
    }
    if clf.svm_ is not None:
        out[f"{prefix}/sv"] = clf.svm_.support_vectors
        out[f"{prefix}/dual_coef"] = clf.svm_.dual_coef
        out[f"{prefix}/intercept"] = clf.svm_.intercept
        out[f"{prefix}/n_support"] = clf.svm_.n_support
        out[f"{prefix}/gamma"] = np.asarray(clf.svm_.gamma)
    if clf.platt_a_ is not None and clf.platt_b_ is not None:
        out[f"{prefix}/platt_a"] = clf.platt_a_
        out[f"{prefix}/platt_b"] = clf.platt_b_
    return out


def _classifier_from(prefix: str, arrays: Mapping[str, npt.NDArray[Any]],
                     kind: str) -> ContextClassifier:
    clf = ContextClassifier(kind=kind)
    clf.classes_ = tuple(str(c) for c in arrays[f"{prefix}/classes"])
    clf.scaler_ = ScalerState(mean=arrays[f"{prefix}/scaler_mean"],
                              scale=arrays[f"{prefix}/scaler_scale"])
    clf.temperature_ = float(arrays[f"{prefix}/temperature"])
    if f"{prefix}/sv" in arrays:
        clf.svm_ = SvmState(
            support_vectors=arrays[f"{prefix}/sv"],
            dual_coef=arrays[f"{prefix}/dual_coef"],
            intercept=arrays[f"{prefix}/intercept"],
            n_support=arrays[f"{prefix}/n_support"].astype(np.int64),
            gamma=float(arrays[f"{prefix}/gamma"]),
        )
    if f"{prefix}/platt_a" in arrays:
        clf.platt_a_ = arrays[f"{prefix}/platt_a"]
        clf.platt_b_ = arrays[f"{prefix}/platt_b"]
    _, clf.weight_, clf.cv_accuracy_, clf.train_accuracy_ = (
        float(v) for v in arrays[f"{prefix}/weights"])
    return clf


def _estimate(model: TransferModel, p: F64Array, threshold: float) -> PropertyEstimate:
    """The estimate of one task from its combined distribution ``p`` ``(n_classes,)``."""
    i = int(np.argmax(p))
    return PropertyEstimate(label=model.classes[i], probability=float(p[i]),
                            classes=tuple(model.classes),
                            probabilities=tuple(float(v) for v in p),
                            low_confidence=bool(p[i] < threshold))


@functools.lru_cache(maxsize=4096)
def context_of(key: str) -> Context:
    """:meth:`Context.parse` of a context key, kept (a bundle asks for the same few keys at
    every trial); :class:`~ikt_ros.errors.ConfigError` like it."""
    return Context.parse(key)


def _plain(model: TransferModel) -> bool:
    """Whether ``model.predict_proba`` is its recogniser's weighted sum of ``context_proba``."""
    rec = type(model.recognizer)
    return (type(model).predict_proba is TransferModel.predict_proba
            and type(model).context_proba is TransferModel.context_proba
            and rec.predict_proba is CombinedRecognizer.predict_proba
            and rec.context_proba is CombinedRecognizer.context_proba
            and rec.combine is CombinedRecognizer.combine)


def _nan_to_none(v: float) -> float | None:
    return None if not np.isfinite(v) else round(float(v), 6)


# -- bundle ------------------------------------------------------------------------------------
@dataclass
class Bundle:
    """A loaded (or freshly trained) bundle: one :class:`TransferModel` per task."""

    manifest: dict[str, Any]
    models: dict[str, TransferModel]
    path: Path | None = None

    @property
    def feature_config_hash(self) -> str:
        """Hash of the target feature configuration the bundle was trained for."""
        return str(self.manifest["feature_config_hash"])

    @property
    def tasks(self) -> list[str]:
        """Recognised properties, e.g. ``['weight', 'content']``."""
        return list(self.models)

    def contexts(self, behavior: str | None = None) -> list[str]:
        """Target context keys the bundle knows (of one behavior, if given)."""
        keys = sorted({k for m in self.models.values() for k in m.recognizer.classifiers_})
        if behavior is None:
            return keys
        return [k for k in keys if context_of(k).behavior == behavior]

    def check_features(self, config_hash: str, where: str = "features") -> None:
        """Refuse features computed with another feature configuration."""
        if config_hash and config_hash != self.feature_config_hash:
            raise BundleError(
                f"{where}: feature configuration {config_hash[:12]} does not match the bundle's "
                f"{self.feature_config_hash[:12]} (trained for robot "
                f"{self.manifest.get('target_robot')!r}); re-extract with the bundle's profile"
            )

    def _trial_rows(self, behavior: str, features: Mapping[str, npt.ArrayLike],
                    config_hash: str) -> dict[str, F64Array]:
        """``(1, D)`` rows of every context of ``behavior`` that the bundle knows and the trial
        has; raises :class:`ModelError` for an unknown behavior or no usable modality."""
        self.check_features(config_hash)
        known = self.contexts(behavior)
        if not known:
            raise ModelError(
                f"behavior {behavior!r}: the bundle has no context of it (contexts: "
                f"{', '.join(self.contexts())})"
            )
        Xs: dict[str, F64Array] = {}
        for key in known:
            modality = context_of(key).modality
            if modality not in features:
                continue
            x = np.asarray(features[modality], dtype=np.float64).reshape(1, -1)
            if x.size == 0:
                raise ModelError(f"{key}: empty feature vector")
            Xs[key] = x
        if not Xs:
            raise ModelError(
                f"behavior {behavior!r}: none of the modalities "
                f"{', '.join(Context.parse(k).modality for k in known)} given"
            )
        return Xs

    def _task_rows(self, task: str, Xs: Mapping[str, F64Array]) -> dict[str, F64Array]:
        """The rows of ``Xs`` that ``task``'s recogniser knows, dimensions checked."""
        model = self.models[task]
        keys = {k: v for k, v in Xs.items() if k in model.recognizer.classifiers_}
        for k, x in keys.items():
            expected = int(self.manifest["tasks"][task]["contexts"][k]["dim"])
            if x.shape[1] != expected:
                raise ModelError(f"{k}: {x.shape[1]} features, the bundle expects {expected}")
        return keys

    def predict(
        self,
        behavior: str,
        features: Mapping[str, npt.ArrayLike],
        *,
        config_hash: str = "",
        threshold: float = 0.0,
    ) -> dict[str, PropertyEstimate]:
        """Estimate every task's property from one trial's ``features[modality]`` ``(D,)``.

        Uses every context of ``behavior`` that the bundle knows and the trial has; raises
        :class:`ModelError` for an unknown behavior, no usable modality or a wrong dimension.
        """
        Xs = self._trial_rows(behavior, features, config_hash)
        out = {}
        for task, model in self.models.items():
            keys = self._task_rows(task, Xs)
            if keys:
                out[task] = _estimate(model, model.predict_proba(keys)[0], threshold)
        return out

    def predict_with_probabilities(
        self,
        behavior: str,
        features: Mapping[str, npt.ArrayLike],
        *,
        config_hash: str = "",
        threshold: float = 0.0,
    ) -> tuple[dict[str, PropertyEstimate], dict[str, dict[str, F64Array]]]:
        """:meth:`predict` and :meth:`context_probabilities` of one trial at once, the same
        results: a model that combines its contexts as a plain weighted sum
        (:class:`~ikt_ros.transfer.TransferModel` with a
        :class:`~ikt_ros.recognition.CombinedRecognizer`) projects and classifies each context
        once for both; others (gated) are asked twice, as the two methods would."""
        Xs = self._trial_rows(behavior, features, config_hash)
        estimates: dict[str, PropertyEstimate] = {}
        probabilities: dict[str, dict[str, F64Array]] = {}
        for task, model in self.models.items():
            keys = self._task_rows(task, Xs)
            if not keys:
                continue
            per = {k: model.context_proba(k, x) for k, x in keys.items()}
            p = (model.recognizer.combine(per) if _plain(model) else model.predict_proba(keys))
            estimates[task] = _estimate(model, p[0], threshold)
            probabilities[task] = {k: v[0] for k, v in per.items()}
        return estimates, probabilities

    def context_probabilities(
        self, behavior: str, features: Mapping[str, npt.ArrayLike], *, config_hash: str = ""
    ) -> dict[str, dict[str, F64Array]]:
        """Per task, per context of ``behavior``: the calibrated ``(n_classes,)`` distribution
        of one trial, in the task's class order (``models[task].classes``).

        The input of :class:`ikt_ros.belief.TrialEvidence`; same checks as :meth:`predict`.
        """
        Xs = self._trial_rows(behavior, features, config_hash)
        out: dict[str, dict[str, F64Array]] = {}
        for task, model in self.models.items():
            keys = self._task_rows(task, Xs)
            if keys:
                out[task] = {k: model.context_proba(k, x)[0] for k, x in keys.items()}
        return out

    # -- writing ------------------------------------------------------------------------------
    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the bundle folder whole (:mod:`ikt_ros.io.outputs`).

        An existing ``path`` is replaced only when it is empty or a bundle folder we wrote;
        anything else raises :class:`~ikt_ros.errors.OutputError` and is left untouched.
        """
        arrays: dict[str, npt.NDArray[Any]] = {}
        extra_files: dict[str, bytes] = {}
        tasks_meta = self.manifest["tasks"]
        for task, model in _stored_models(self.models):
            for key, clf in model.recognizer.classifiers_.items():
                arrays.update(_classifier_arrays(f"{task}/{key}/clf", clf))
                arrays[f"{task}/{key}/clf/weights"] = np.array(
                    [model.recognizer.weights_[key], clf.weight_, clf.cv_accuracy_,
                     clf.train_accuracy_])
                projection = model.projections.get(key)
                if projection is not None:
                    for name, value in projection.to_arrays().items():
                        arrays[f"{task}/{key}/kema/{name}"] = np.asarray(value)
                generator = model.generators.get(key)
                if isinstance(generator, list):  # several sources: one network each
                    for i, edn in enumerate(generator):
                        extra_files[f"edn-{task}-{key}-{i}.safetensors"] = _edn_safetensors(edn)
                    _task_meta(tasks_meta, task)["contexts"][key]["edn_params"] = [
                        edn.get_params() for edn in generator]
                elif generator is not None:
                    extra_files[f"edn-{task}-{key}.safetensors"] = _edn_safetensors(generator)
                    _task_meta(tasks_meta, task)["contexts"][key]["edn_params"] = (
                        generator.get_params())
        buffer = io.BytesIO()
        # stored, not deflated: support vectors and kernel coefficients hardly compress (a KEMA
        # bundle: 15.7 MB raw, 14.9 MB deflated), and inflating them was half of load_npz's
        # time at every load (and deflating 0.6 s at every save); load_npz reads both forms
        np.savez(buffer, **arrays)  # type: ignore[arg-type]
        files = {ARRAYS: buffer.getvalue(), **extra_files}
        manifest = dict(self.manifest)
        manifest["files"] = {name: _sha256(data) for name, data in sorted(files.items())}
        files[MANIFEST] = (json.dumps(manifest, indent=1) + "\n").encode("utf-8")
        files[MANIFEST_SUM] = checksum_line(files[MANIFEST], MANIFEST)
        target = write_folder(path, files, BUNDLE_FOLDER)
        self.manifest = manifest
        self.path = target
        return target


def _stored_models(models: Mapping[str, TransferModel]) -> list[tuple[str, TransferModel]]:
    """The models whose arrays a bundle stores: each task's, or for a gated task each of its
    candidates under ``<task>@<method>``."""
    from ikt_ros.gating.model import GatedModel

    out: list[tuple[str, TransferModel]] = []
    for task, model in models.items():
        if isinstance(model, GatedModel):
            out.extend((f"{task}@{m}", comp) for m, comp in model.components.items())
        else:
            out.append((task, model))
    return out


def _task_meta(tasks_meta: Mapping[str, Any], stored: str) -> Any:
    """The manifest section of a stored model name (``weight`` or ``weight@kema``)."""
    task, _, method = stored.partition("@")
    return tasks_meta[task]["components"][method] if method else tasks_meta[task]


def _contexts_meta(model: TransferModel, target_config: FeatureConfig) -> dict[str, Any]:
    dims = target_config.dims()
    contexts = {}
    for key, clf in model.recognizer.classifiers_.items():
        contexts[key] = {
            "source_context": model.pairs.get(key, key),
            "projection": "kema" if key in model.projections else "none",
            "weight": round(model.recognizer.weights_[key], 6),
            "raw_weight": round(clf.weight_, 6),
            "dim": dims.get(Context.parse(key).modality, 0),
            "cv_accuracy": _nan_to_none(clf.cv_accuracy_),
            "train_accuracy": round(clf.train_accuracy_, 6),
        }
    return contexts


def _gated_meta(model: Any, target_config: FeatureConfig) -> dict[str, Any]:
    """A gated task's manifest: per context its gate (method, weights, why, evidence) and
    combination weight, and per candidate the usual context section."""
    dims = target_config.dims()
    contexts = {
        key: {"source_context": model.pairs.get(key, key), "projection": "gated",
              "weight": round(model.context_weights[key], 6),
              "dim": dims.get(Context.parse(key).modality, 0), "gate": gate.to_dict()}
        for key, gate in model.gates.items()
    }
    components = {m: {"classes": list(comp.classes),
                      "contexts": _contexts_meta(comp, target_config)}
                  for m, comp in model.components.items()}
    return {"classes": list(model.classes), "contexts": contexts, "components": components}


def _edn_safetensors(generator: Any) -> bytes:
    from safetensors.numpy import save

    tensors = {k: np.ascontiguousarray(v) for k, v in generator.to_arrays().items()}
    return bytes(save(tensors))


def build_bundle(
    models: Mapping[str, TransferModel],
    *,
    target_robot: str,
    target_config: FeatureConfig,
    source_robot: str | None,
    source_config: FeatureConfig | None,
    target_objects: Sequence[str],
    belief: Mapping[str, Any] | None = None,
    source_tables: Mapping[str, Any] | None = None,
    sources: Sequence[Mapping[str, Any]] | None = None,
    source_masses: Sequence[float] | None = None,
    belief_options: Mapping[str, Any] | None = None,
) -> Bundle:
    """Wrap trained task models (all of one method) in a :class:`Bundle` with its manifest.

    ``belief``: ``manifest["belief"]`` as given; by default it is fitted on the models' own
    out-of-fold evidence (:func:`ikt_ros.belief.learn.belief_from_models`), with the source
    robot's statistics as a prior when ``source_tables``
    (:func:`ikt_ros.belief.source.source_tables`) are given; ``source_masses``: the candidate
    weights of the source's episodes (default :data:`ikt_ros.belief.blend.SOURCE_MASSES`,
    chosen on the target's held-out objects; ``(inf,)``: the source's alone).
    ``belief_options``: more keyword arguments of :func:`ikt_ros.belief.learn.fit_belief`
    (``margin``, ``temperature_prior``, ``stop``; the demo's, :data:`ikt_ros.demo.DEMO_BELIEF`).
    ``sources``: ``manifest["sources"]``, one entry per source robot
    (:meth:`ikt_ros.sources.Sources.manifest`); with several, ``source_robot`` reads
    ``baxter+fetch`` and ``source_config`` is the first one's.
    """
    if not models:
        raise ModelError("build_bundle: no task models")
    from ikt_ros.gating.model import GatedModel

    if belief is None:
        from ikt_ros.belief.blend import SOURCE_MASSES
        from ikt_ros.belief.durations import DURATIONS_FROM, behavior_durations
        from ikt_ros.belief.learn import belief_from_models

        first_options = next(iter(models.values())).options
        belief = belief_from_models(models, durations_s=behavior_durations(),
                                    durations_from=DURATIONS_FROM,
                                    source_tables=source_tables,
                                    seed=first_options.seed,
                                    source_masses=tuple(source_masses or SOURCE_MASSES),
                                    **dict(belief_options or {})).to_manifest()
    first = next(iter(models.values())).options
    tasks: dict[str, Any] = {}
    for task, model in models.items():
        if isinstance(model, GatedModel):
            tasks[task] = _gated_meta(model, target_config)
            continue
        tasks[task] = {"classes": list(model.classes),
                       "contexts": _contexts_meta(model, target_config)}
    manifest: dict[str, Any] = {
        "format": BUNDLE_FORMAT,
        "format_version": BUNDLE_VERSION,
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "versions": _versions(),
        "method": first.method,
        "correspondence": first.correspondence,
        "classifier": first.classifier,
        "kema_preset": first.kema_preset,
        "augment": first.augment,
        "seed": first.seed,
        "source_robot": source_robot,
        "target_robot": target_robot,
        "feature_config": target_config.to_dict(),
        "feature_config_hash": target_config.config_hash(),
        "source_feature_config_hash": source_config.config_hash() if source_config else None,
        "target_objects": list(target_objects),
        "sources": [dict(s) for s in sources or ()],
        "tasks": tasks,
        "belief": dict(belief),
        "class_support": _class_support(models, target_objects),
    }
    if first.method == "gated":
        manifest["gate_methods"] = list(first.gate_methods)
        manifest["gate_params"] = dict(first.gate_params)
    return Bundle(manifest=manifest, models=dict(models))


def _class_support(models: Mapping[str, TransferModel],
                   target_objects: Sequence[str]) -> dict[str, Any]:
    """``manifest["class_support"]``: per task, the target's objects per class the bundle
    knows, and which classes out-of-fold evidence could not test
    (:mod:`ikt_ros.gating.support`)."""
    from ikt_ros.gating.support import class_support

    out: dict[str, Any] = {}
    for task, model in models.items():
        support = class_support(target_objects, task, model.classes)
        if support is not None:
            out[task] = support.to_dict()
    return out


def load_bundle(path: str | os.PathLike[str]) -> Bundle:
    """Read and verify a bundle folder (see the module docstring for the checks)."""
    folder = Path(path)
    manifest_path = folder / MANIFEST
    manifest = read_versioned_json(
        manifest_path, fmt=BUNDLE_FORMAT, version_key="format_version", version=BUNDLE_VERSION,
        error=BundleError, kind="bundle", missing=f"{folder}: not a model bundle (no {MANIFEST})",
        upgrade="; retrain with 'ikt train'", checksum=MANIFEST_SUM,
    )
    files = manifest.get("files")
    if not isinstance(files, dict) or ARRAYS not in files:
        raise BundleError(f"{manifest_path}: manifest lists no {ARRAYS}")
    payloads: dict[str, bytes] = {}
    for name, digest in files.items():
        if (not isinstance(name, str) or not name or "/" in name or "\\" in name
                or "\0" in name or name.startswith(".") or name in (MANIFEST, MANIFEST_SUM)):
            raise BundleError(f"{manifest_path}: invalid file name {name!r}")
        data, actual = read_hashed(folder / name, folder=folder, error=BundleError)
        if actual != digest:
            raise BundleError(f"{folder / name}: SHA-256 mismatch (tampered or truncated)")
        payloads[name] = data
    arrays = load_npz(payloads[ARRAYS], str(folder / ARRAYS), error=BundleError)
    try:
        config = FeatureConfig.from_dict(manifest["feature_config"], str(manifest_path))
        if config.config_hash() != manifest["feature_config_hash"]:
            raise BundleError(f"{manifest_path}: feature_config does not match its hash")
        kema = _kema_arrays(arrays)
        models = {task: _model_from(manifest, task, arrays, kema) for task in manifest["tasks"]}
    except BundleError:
        raise
    except (KeyError, TypeError, ValueError, AttributeError, IndexError, IktError) as err:
        # a manifest whose fields have the wrong shape (a list for a mapping, ...) or arrays
        # that do not fit it: the bundle is inconsistent, whatever the exact failure.
        raise BundleError(f"{folder}: inconsistent bundle ({err!r})") from err
    return Bundle(manifest=manifest, models=models, path=folder)


def _model_from(manifest: Mapping[str, Any], task: str, arrays: Mapping[str, npt.NDArray[Any]],
                kema: Mapping[str, Mapping[str, Any]]) -> TransferModel:
    if manifest["method"] == "gated":
        return _gated_from(manifest, task, arrays, kema)
    return _plain_model_from(manifest, task, arrays, manifest["tasks"][task],
                             str(manifest["method"]), task, kema)


def _gated_from(manifest: Mapping[str, Any], task: str, arrays: Mapping[str, npt.NDArray[Any]],
                kema: Mapping[str, Mapping[str, Any]]) -> TransferModel:
    from ikt_ros.gating.gate import GateDecision
    from ikt_ros.gating.model import GatedModel, facade

    meta = manifest["tasks"][task]
    components = {
        m: _plain_model_from(manifest, task, arrays, cmeta, m, f"{task}@{m}", kema)
        for m, cmeta in meta["components"].items()
    }
    gates = {k: GateDecision.from_dict(c["gate"]) for k, c in meta["contexts"].items()}
    unknown = {m for g in gates.values() for m in g.weights} - set(components)
    if unknown:
        raise BundleError(f"task {task}: gate weighs candidates not in the bundle: "
                          f"{', '.join(sorted(unknown))}")
    options = TransferOptions(
        method="gated", task=task, correspondence=manifest["correspondence"],
        classifier=manifest["classifier"], augment=int(manifest["augment"]),
        seed=int(manifest["seed"]), kema_preset=str(manifest.get("kema_preset", "scaled")),
        gate_methods=tuple(components), gate_params=dict(manifest.get("gate_params", {})),
    )
    first = next(iter(components.values()))
    model = GatedModel(
        options=options, pairs={k: v["source_context"] for k, v in meta["contexts"].items()},
        recognizer=first.recognizer, components=components, gates=gates,
        context_weights={k: float(c["weight"]) for k, c in meta["contexts"].items()},
    )
    model.recognizer = facade(model)
    return model


def _kema_arrays(arrays: Mapping[str, npt.NDArray[Any]]) -> dict[str, dict[str, Any]]:
    """``arrays`` ``"<task>/<context>/kema/<name>"`` grouped as ``{"<task>/<context>/kema/":
    {name: array}}``, in one pass over the archive (not one pass per context)."""
    groups: dict[str, dict[str, Any]] = {}
    for k, v in arrays.items():
        at = k.find("/kema/")
        if at >= 0:
            groups.setdefault(k[:at + 6], {})[k[at + 6:]] = v
    return groups


def _plain_model_from(manifest: Mapping[str, Any], task: str,
                      arrays: Mapping[str, npt.NDArray[Any]], meta: Mapping[str, Any],
                      method: str, prefix_task: str,
                      kema: Mapping[str, Mapping[str, Any]]) -> TransferModel:
    from ikt_ros.transfer import ScaledKEMA

    kind = manifest["classifier"]
    recognizer = CombinedRecognizer(kind=kind)
    projections: dict[str, Any] = {}
    for key, ctx in meta["contexts"].items():
        recognizer.classifiers_[key] = _classifier_from(f"{prefix_task}/{key}/clf", arrays, kind)
        recognizer.weights_[key] = float(arrays[f"{prefix_task}/{key}/clf/weights"][0])
        if ctx["projection"] == "kema":
            projections[key] = ScaledKEMA.from_arrays(
                dict(kema.get(f"{prefix_task}/{key}/kema/", {})))
    recognizer.classes_ = tuple(meta["classes"])
    options = TransferOptions(
        method=method, task=task, correspondence=manifest["correspondence"],
        classifier=kind, augment=int(manifest["augment"]), seed=int(manifest["seed"]),
        kema_preset=str(manifest.get("kema_preset", "scaled")),
    )
    pairs = {k: v["source_context"] for k, v in meta["contexts"].items()}
    return TransferModel(options=options, pairs=pairs, recognizer=recognizer,
                         projections=projections)
