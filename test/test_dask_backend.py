"""The evaluation sweep on a Dask cluster gives the same report as the sequential run.

Needs the optional extra (``pip install 'ikt_ros[dask]'``); skipped without it.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from conftest import synthetic_dataset

from ikt_ros.cli import main
from ikt_ros.evaluation.folds import make_folds
from ikt_ros.evaluation.property import run_property_protocol
from ikt_ros.evaluation.setup import EvalSetup, resolve_pairs

distributed = pytest.importorskip("distributed")

METHODS = ("baseline", "kema")
COUNTS = [4, 8]


@pytest.fixture(scope="module")
def cluster() -> Any:
    """An in-process cluster: 2 single-threaded workers, no dashboard."""
    with distributed.LocalCluster(processes=False, n_workers=2, threads_per_worker=1,
                                  dashboard_address=None) as local:
        yield local


@pytest.fixture(scope="module")
def setup() -> EvalSetup:
    target = synthetic_dataset("toy", behaviors=("shake",), seed=0)
    source = synthetic_dataset("src", behaviors=("shake",), seed=1, mixing_seed=7)
    pairs = resolve_pairs(target, "toy", source, "src", "shake-force", "shake-effort")
    return EvalSetup(target=target, target_robot="toy", task="weight", pairs=pairs,
                     source=source, source_robot="src", torch_threads=1)


def _strip(report: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in report.items() if k != "elapsed_s"}


def test_dask_backend_equals_sequential(setup: EvalSetup, cluster: Any) -> None:
    folds = make_folds(setup.target.objects("toy"), "weight", n_folds=2, seed=0)
    sequential = run_property_protocol(setup, METHODS, folds, COUNTS, jobs=1,
                                       backend="sequential", progress=False)
    with distributed.Client(cluster):
        on_dask = run_property_protocol(setup, METHODS, folds, COUNTS, jobs=2, backend="dask",
                                        progress=False)
    assert _strip(on_dask) == _strip(sequential)
    assert set(on_dask["methods"]) == set(METHODS)


@pytest.fixture(scope="module")
def saved(setup: EvalSetup, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return setup.target.save(tmp_path_factory.mktemp("dask") / "toy")


def test_evaluate_connects_to_a_running_scheduler(saved: Path, cluster: Any,
                                                  tmp_path: Path) -> None:
    data = saved
    common = ["evaluate", "--target", str(data), "--task", "weight", "--counts", "4,8",
              "--repeats", "2", "--quiet"]
    assert main([*common, "--backend", "sequential", "--json", str(tmp_path / "seq.json")]) == 0
    assert main([*common, "--backend", "dask", "--scheduler",
                 cluster.scheduler_address, "--json", str(tmp_path / "dask.json")]) == 0
    seq = json.loads((tmp_path / "seq.json").read_text(encoding="utf-8"))
    on_dask = json.loads((tmp_path / "dask.json").read_text(encoding="utf-8"))
    assert _strip(on_dask) == _strip(seq)


def test_scheduler_needs_the_dask_backend(saved: Path, tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["evaluate", "--target", str(saved), "--task", "weight", "--backend", "loky",
                 "--scheduler", "tcp://127.0.0.1:1", "--json", str(tmp_path / "x.json")])
    assert code == 2
    assert "--scheduler is for --backend dask" in capsys.readouterr().err
