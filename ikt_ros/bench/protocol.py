"""Wall time of the full property protocol on a feature dataset (``ikt bench --full-protocol``).

Both tasks, baseline + KEMA + EDN, 10 seeded folds, cross-context transfer on one robot's data
(the README's setting: source ``shake-force`` -> target ``shake-effort``, ``--augment 5``, the
object counts 4-20 of the README's transfer table, 1000 EDN epochs), run with the parallel
runner on every core, exactly as ``ikt evaluate`` runs each task.

Tasks share nothing: the protocol orders each fold's training objects round-robin over the
*task's* classes, so the weight and content sweeps train on different object prefixes and no
KEMA/EDN fit of one task can be reused by the other (``train_transfer``'s projection cache
would only hit on identical object sets and seeds). ``ikt evaluate`` takes one ``--task`` per
call; the bench runs the two back to back, as two calls would.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

WEIGHT_COUNTS: tuple[int, ...] = (4, 5, 6, 7, 8, 9, 10, 15, 20)
CONTENT_COUNTS: tuple[int, ...] = (7, 8, 9, 10, 11, 12, 15, 20)
METHODS: tuple[str, ...] = ("baseline", "kema", "edn")


@dataclass(frozen=True)
class ProtocolSettings:
    """What the timed protocol runs; the defaults are the full measurement."""

    folds: int = 10
    weight_counts: tuple[int, ...] = WEIGHT_COUNTS
    content_counts: tuple[int, ...] = CONTENT_COUNTS
    edn_epochs: int = 1000
    augment: int = 5
    source_context: str = "shake-force"
    target_context: str = "shake-effort"
    seed: int = 0
    jobs: int | None = None
    backend: str = "loky"

    @property
    def is_full(self) -> bool:
        """Whether these are the settings the 30-minute target is about."""
        return (self.folds, self.weight_counts, self.content_counts, self.edn_epochs,
                self.augment) == (10, WEIGHT_COUNTS, CONTENT_COUNTS, 1000, 5)


def measure(dataset: str | Path, settings: ProtocolSettings,
            progress: bool = True) -> dict[str, Any]:
    """Run the protocol for weight and content; minutes in all and per task."""
    from ikt_ros.dataset import FeatureDataset
    from ikt_ros.evaluation.backends import backend_session
    from ikt_ros.evaluation.folds import make_folds
    from ikt_ros.evaluation.property import run_property_protocol
    from ikt_ros.evaluation.runner import default_jobs
    from ikt_ros.evaluation.setup import EvalSetup, resolve_pairs

    data = FeatureDataset.load(dataset)
    robot = data.single_robot()
    pairs = resolve_pairs(data, robot, data, robot, settings.source_context,
                          settings.target_context)
    jobs = settings.jobs or (-1 if settings.backend == "dask" else default_jobs())
    per_task: dict[str, Any] = {}
    started = time.perf_counter()
    with backend_session(settings.backend):  # dask: $IKT_DASK_SCHEDULER or a local cluster
        for task, counts in (("weight", settings.weight_counts),
                             ("content", settings.content_counts)):
            setup = EvalSetup(target=data, target_robot=robot, task=task, pairs=pairs,
                              augment=settings.augment, seed=settings.seed, source=data,
                              source_robot=robot, edn_epochs=settings.edn_epochs,
                              torch_threads=1 if jobs != 1 else 0)
            folds = make_folds(data.objects(robot), task, n_folds=settings.folds,
                               seed=settings.seed)
            task_start = time.perf_counter()
            report = run_property_protocol(setup, METHODS, folds, list(counts), jobs=jobs,
                                           backend=settings.backend, progress=progress)
            per_task[task] = {"seconds": round(time.perf_counter() - task_start, 1),
                              "mDA": report["mDA"], "a_all": report["a_all"]["mean"]}
    minutes = (time.perf_counter() - started) / 60.0
    return {
        "full_protocol_minutes": round(minutes, 2),
        "details": {"dataset": str(dataset), "robot": robot, "jobs": jobs,
                    "settings": {**asdict(settings), "jobs": jobs}, "full": settings.is_full,
                    "per_task": per_task},
    }
