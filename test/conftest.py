"""Shared fixtures: the real data folder (skipped when absent) and seeded synthetic datasets."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from ikt_ros.catalogue import catalogue, parse_object
from ikt_ros.config import FeatureConfig
from ikt_ros.dataset import FeatureDataset
from ikt_ros.records import Context

SHARED = Path(os.environ.get("IKT_SHARED", Path(__file__).resolve().parents[2] / "shared"))
UR5_DIR = SHARED / "data" / "ur5_discretized"


@pytest.fixture(scope="session")
def ur5_upstream_files() -> tuple[Path, Path]:
    """The published UR5 pickles, or skip when ../shared is absent."""
    data = UR5_DIR / "dataset_discretized.bin"
    meta = UR5_DIR / "dataset_metadata_discretized.bin"
    if not (data.is_file() and meta.is_file()):
        pytest.skip(f"real UR5 data not found under {UR5_DIR}")
    return data, meta


def small_config(joints: int = 3) -> FeatureConfig:
    """A feature configuration with ``joints`` joints (effort dim 10 * joints)."""
    return FeatureConfig(joints=tuple(f"j{i}" for i in range(joints)))


def synthetic_dataset(
    robot: str = "toy",
    *,
    objects: int | list[str] = 95,
    trials: int = 5,
    behaviors: tuple[str, ...] = ("shake", "hold"),
    joints: int = 3,
    noise: float = 1.0,
    seed: int = 0,
    mixing_seed: int | None = None,
) -> FeatureDataset:
    """Seeded features whose mean follows each object's mass and contents, plus noise.

    Every context is a random linear map (``mixing_seed``) of the same latent property code,
    so two robots made with different ``mixing_seed`` share structure but not feature spaces.
    """
    rng = np.random.default_rng(seed)
    mix_rng = np.random.default_rng(seed if mixing_seed is None else mixing_seed)
    names = list(catalogue()) if isinstance(objects, int) else list(objects)
    if isinstance(objects, int):
        names = names[:objects] if objects < len(names) else names
    config = small_config(joints)
    dims = config.dims()
    ds = FeatureDataset()
    ds.add_robot(robot, config)
    contents = sorted({parse_object(n).content for n in catalogue()})
    for behavior in behaviors:
        for modality, dim in dims.items():
            A = mix_rng.normal(size=(1 + len(contents), dim))
            X, obj, tri = [], [], []
            for name in names:
                info = parse_object(name)
                code = np.zeros(1 + len(contents))
                code[0] = info.mass_g / 50.0
                code[1 + contents.index(info.content)] = 2.0
                mean = code @ A + 0.3 * rng.normal(size=dim)
                for t in range(trials):
                    X.append(mean + noise * rng.normal(size=dim))
                    obj.append(name)
                    tri.append(t)
            ds.add(robot, Context(behavior, modality), np.array(X), obj, tri)
    return ds


@pytest.fixture(scope="session")
def toy_dataset() -> FeatureDataset:
    """95 objects x 5 trials, two behaviors x three modalities."""
    return synthetic_dataset()


if os.environ.get("IKT_VERIFY_BATCH_DECODE"):
    # Opt-in (issue 16): every CDR bag any test opens is checked message by message, batch
    # decoder against rosbags (test_batch_decode.verify_open). `IKT_VERIFY_BATCH_DECODE=1 pytest`.

    @pytest.fixture(autouse=True)
    def _verify_batch_decode(monkeypatch: pytest.MonkeyPatch) -> None:
        from test_batch_decode import verify_open

        from ikt_ros.io import bags

        original = bags.BagReader.open

        def open_and_verify(self: bags.BagReader) -> None:
            original(self)
            verify_open(self)

        monkeypatch.setattr(bags.BagReader, "open", open_and_verify)
