"""Seeded inputs of the measurements: feature datasets, a two-domain problem, model bundles.

Sizes follow the real protocol (95 objects x 5 trials per robot and context, a target that
explored a few objects) so that support-vector counts, KEMA bases and EDN batches are realistic;
the values are synthetic: each context is a fixed random linear map of the object's property code
(mass, content) plus a per-object offset and per-trial noise.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from ikt_ros.catalogue import CONTENTS, EMPTY_CONTENT, catalogue, parse_object
from ikt_ros.config import FeatureConfig
from ikt_ros.dataset import FeatureDataset
from ikt_ros.records import Context

F64 = npt.NDArray[np.float64]
_CONTENTS = (EMPTY_CONTENT, *CONTENTS)


def property_code(name: str) -> F64:
    """``(1 + 7,)`` code of a catalogue object: mass / 50 g, then a one-hot content."""
    info = parse_object(name)
    code = np.zeros(1 + len(_CONTENTS))
    code[0] = info.mass_g / 50.0
    code[1 + _CONTENTS.index(info.content)] = 2.0
    return code


def property_dataset(
    robot: str,
    config: FeatureConfig,
    *,
    behaviors: tuple[str, ...],
    objects: tuple[str, ...] | None = None,
    trials: int = 5,
    noise: float = 1.0,
    seed: int = 0,
) -> FeatureDataset:
    """Features of ``objects`` (default: the 95) x ``trials`` for every behavior x modality.

    Dimensions are ``config.dims()``; a context's rows are ``code @ A + offset + noise * e``
    with ``A`` ``(8, D)`` drawn per context (seeded), so two robots with different seeds share
    the property structure but not the feature space.
    """
    rng = np.random.default_rng(seed)
    names = tuple(catalogue()) if objects is None else objects
    codes = np.stack([property_code(n) for n in names])  # (n_objects, 8)
    ds = FeatureDataset()
    ds.add_robot(robot, config)
    for behavior in behaviors:
        for modality, dim in config.dims().items():
            A = rng.normal(size=(codes.shape[1], dim))
            means = codes @ A + 0.3 * rng.normal(size=(len(names), dim))
            X = np.repeat(means, trials, axis=0) + noise * rng.normal(size=(len(names) * trials,
                                                                            dim))
            ds.add(robot, Context(behavior, modality), X, np.repeat(names, trials).tolist(),
                   np.tile(np.arange(trials), len(names)))
    return ds


@dataclass(frozen=True)
class TwoDomainProblem:
    """A seeded classification problem seen by two robots (KEMA's setting).

    ``X[d]`` ``(n_d, D_d)`` standardised training rows of domain ``d`` with labels ``y[d]``;
    ``X_test`` ``(m, D_1)`` held-out target (domain 1) rows with labels ``y_test``.
    """

    X: tuple[F64, F64]
    y: tuple[npt.NDArray[np.str_], npt.NDArray[np.str_]]
    X_test: F64
    y_test: npt.NDArray[np.str_]


def two_domain_problem(
    n: int,
    *,
    n_test: int = 1000,
    dims: tuple[int, int] = (70, 60),
    n_classes: int = 7,
    latent: int = 8,
    seed: int = 0,
) -> TwoDomainProblem:
    """``n`` training rows in all (half per domain) and ``n_test`` held-out target rows.

    Both domains observe the same ``latent``-dimensional class clusters through their own
    random linear map into ``dims[d]`` features, with class overlap and feature noise; each
    domain is standardised with its training statistics (KEMA's ``scaled`` preset). With
    KEMA's kernel width (15 x the mean distance) the kernels have numerical rank ~60-100,
    like the real UR5 contexts (72-99 at tolerance 1e-8).
    """
    rng = np.random.default_rng(seed)
    centres = 1.2 * rng.normal(size=(n_classes, latent))
    sizes = (n // 2, n - n // 2 + n_test)
    Xs: list[F64] = []
    ys: list[npt.NDArray[np.str_]] = []
    for d, size in enumerate(sizes):
        mix = rng.normal(size=(latent, dims[d]))
        labels = rng.integers(0, n_classes, size=size)
        Z = centres[labels] + rng.normal(size=(size, latent))
        X = np.tanh(Z @ mix / np.sqrt(latent)) + 0.3 * rng.normal(size=(size, dims[d]))
        Xs.append(X)
        ys.append(np.asarray([f"class{k}" for k in labels], dtype=np.str_))
    train_1 = n - n // 2
    X0, X1, X1_test = Xs[0], Xs[1][:train_1], Xs[1][train_1:]
    m0, s0 = X0.mean(axis=0), X0.std(axis=0)
    m1, s1 = X1.mean(axis=0), X1.std(axis=0)
    return TwoDomainProblem(
        X=((X0 - m0) / s0, (X1 - m1) / s1),
        y=(ys[0], ys[1][:train_1]),
        X_test=(X1_test - m1) / s1,
        y_test=ys[1][train_1:],
    )


@dataclass
class Workspace:
    """A temporary folder and lazily trained model bundles shared by the measurements.

    ``behaviors``: what the bundles (and the simulated sessions) cover. Bundles are trained on
    :func:`property_dataset` features with the UR5 profile's feature configuration (target) and
    Baxter's (source), so they accept features extracted from simulated UR5 trials.
    """

    behaviors: tuple[str, ...]
    quick: bool
    seed: int = 0
    root: Path = field(default_factory=lambda: Path(tempfile.mkdtemp(prefix="ikt-bench-")))
    _bundles: dict[str, Path] = field(default_factory=dict)
    _data: tuple[FeatureDataset, FeatureDataset] | None = None
    _cache: dict[tuple[Any, ...], Any] = field(default_factory=dict)

    def target_objects(self) -> list[str]:
        """The target robot's explored objects: a class-balanced 10 (quick) or 20."""
        from ikt_ros.evaluation.folds import balanced_order

        order = balanced_order(catalogue(), "content", np.random.default_rng(self.seed))
        return order[: 10 if self.quick else 20]

    def datasets(self) -> tuple[FeatureDataset, FeatureDataset]:
        """``(source "baxter", target "ur5")`` synthetic feature datasets."""
        if self._data is None:
            from ikt_ros.config import load_profile

            source = property_dataset("baxter", load_profile("baxter").features,
                                      behaviors=self.behaviors, seed=self.seed + 1)
            target = property_dataset("ur5", load_profile("ur5").features,
                                      behaviors=self.behaviors, seed=self.seed + 2)
            self._data = (source, target)
        return self._data

    def bundle(self, method: str) -> Path:
        """The saved bundle of ``method`` (weight and content), trained on first use."""
        if method in self._bundles:
            return self._bundles[method]
        from ikt_ros.bundle import build_bundle
        from ikt_ros.transfer import TransferOptions, train_transfer

        source, target = self.datasets()
        objects = self.target_objects()
        pairs = [(c, c) for c in target.contexts("ur5")]
        models = {}
        for task in ("weight", "content"):
            options = TransferOptions(method=method, task=task, seed=self.seed, edn_epochs=50)
            models[task] = train_transfer(
                options, target, "ur5", objects, pairs, source=source, source_robot="baxter",
                source_objects=source.objects("baxter"), projection_cache=self._cache)
        bundle = build_bundle(models, target_robot="ur5",
                              target_config=target.feature_config("ur5"),
                              source_robot="baxter",
                              source_config=source.feature_config("baxter"),
                              target_objects=objects)
        path = bundle.save(self.root / f"bundle-{method}")
        self._bundles[method] = path
        return path

    def cleanup(self) -> None:
        """Remove the temporary folder."""
        import shutil

        shutil.rmtree(self.root, ignore_errors=True)
