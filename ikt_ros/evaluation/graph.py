"""Run a graph of units with dependencies on worker processes, the longest path first.

:func:`~ikt_ros.evaluation.runner.run_units` runs a list of independent units and waits for
all of them; a job made of stages (simulate, extract, train, replay) then leaves a core idle
at every stage boundary while the last unit of a stage runs. :func:`run_graph` takes every
unit of every stage at once, each naming the units it needs, and hands a worker the ready unit
with the longest expected remaining path (its own cost plus the most expensive chain of units
that wait on it, the "upward rank" of list scheduling), so the longest chain starts first and
later stages fill the cores while earlier ones finish.

A :class:`Unit` is either a worker unit (``fn`` a module-level function, sent to a
joblib/loky worker with the arguments ``args`` builds from its dependencies' results) or a
``local`` one, run in this process as soon as it is ready (cheap glue: merging, saving). Each
unit runs under one BLAS/OpenMP thread in every case, so a unit's result does not depend on
``jobs`` or on where it ran. ``jobs=1`` runs everything here, in the same priority order.

Every unit leaves a :class:`Span` (start and end on the monotonic clock, relative to the start
of the run, its CPU seconds and the worker's process id; 0 for this process): the timeline.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, wait
from dataclasses import dataclass
from typing import Any

from tqdm import tqdm

Args = Callable[[Mapping[str, Any]], tuple[Any, ...]]
"""Builds a unit's arguments from the results of the units it depends on (by name)."""


@dataclass(frozen=True)
class Unit:
    """One unit of work: ``fn(*args(results))`` once every unit in ``deps`` has finished.

    ``cost``: expected CPU seconds (only the order depends on it, never a result); ``stage``:
    the label its span is counted under; ``local``: run in this process, not in a worker.
    """

    name: str
    fn: Callable[..., Any]
    args: Args | tuple[Any, ...] = ()
    deps: tuple[str, ...] = ()
    cost: float = 1.0
    stage: str = ""
    local: bool = False


@dataclass(frozen=True)
class Span:
    """Where and when a unit ran: seconds from the start of :func:`run_graph`."""

    name: str
    stage: str
    worker: int
    start_s: float
    end_s: float
    cpu_s: float

    def to_dict(self) -> dict[str, Any]:
        """JSON form (results.json's ``timeline``)."""
        return {"name": self.name, "stage": self.stage, "worker": self.worker,
                "start_s": round(self.start_s, 2), "end_s": round(self.end_s, 2),
                "cpu_s": round(self.cpu_s, 2)}


def ranks(units: Sequence[Unit]) -> dict[str, float]:
    """Upward rank of each unit: its cost plus the largest rank among the units that need it.

    Raises :class:`ValueError` for a duplicate name, an unknown dependency or a cycle.
    """
    by_name = {u.name: u for u in units}
    if len(by_name) != len(units):
        raise ValueError("run_graph: two units have the same name")
    children: dict[str, list[str]] = {u.name: [] for u in units}
    for u in units:
        for d in u.deps:
            if d not in by_name:
                raise ValueError(f"run_graph: unit {u.name!r} needs unknown unit {d!r}")
            children[d].append(u.name)
    out: dict[str, float] = {}
    visiting: set[str] = set()

    def rank(name: str) -> float:
        if name in out:
            return out[name]
        if name in visiting:
            raise ValueError(f"run_graph: a cycle through unit {name!r}")
        visiting.add(name)
        value = by_name[name].cost + max((rank(c) for c in children[name]), default=0.0)
        visiting.discard(name)
        out[name] = value
        return value

    for u in units:
        rank(u.name)
    return out


def run_graph(
    units: Sequence[Unit],
    *,
    jobs: int = 1,
    desc: str = "running",
    progress: bool = True,
    on_done: Callable[[str, Any], Sequence[Unit] | None] | None = None,
) -> tuple[dict[str, Any], list[Span]]:
    """Run every unit (module docstring); returns the results by name and the timeline.

    ``on_done(name, result)`` is called in this process after each unit, in completion order;
    it may return new units (work whose shape a result decides), which join the graph (their
    ``deps`` may name finished units). A unit that raises stops the run: the exception
    propagates once the running units are done (nothing new is started).
    """
    units = list(units)
    rank = ranks(units)
    by_name = {u.name: u for u in units}
    waiting = {u.name: set(u.deps) for u in units}
    needed_by: dict[str, list[str]] = {u.name: [] for u in units}
    for u in units:
        for d in u.deps:
            needed_by[d].append(u.name)
    order = {u.name: i for i, u in enumerate(units)}
    results: dict[str, Any] = {}
    spans: list[Span] = []
    ready = [u.name for u in units if not u.deps]
    start = time.monotonic()
    bar = tqdm(total=len(units), desc=desc, disable=not progress, unit="unit", leave=False)

    def add(new: Sequence[Unit]) -> None:
        nonlocal rank
        units.extend(new)
        rank = ranks(units)  # raises for a clash, an unknown dependency or a cycle
        for u in new:
            by_name[u.name] = u
            order[u.name] = len(order)
            needed_by[u.name] = []
        for u in new:
            waiting[u.name] = {d for d in u.deps if d not in results}
            for d in waiting[u.name]:
                needed_by[d].append(u.name)
            if not waiting[u.name]:
                ready.append(u.name)
        bar.total = len(units)
        bar.refresh()

    def finish(name: str, result: Any, span: Span) -> None:
        results[name] = result
        spans.append(span)
        bar.update()
        for child in needed_by[name]:
            waiting[child].discard(name)
            if not waiting[child]:
                ready.append(child)
        if on_done is not None:
            add(on_done(name, result) or ())

    def run_here(name: str) -> None:
        unit = by_name[name]
        value, t0, t1, cpu, _ = _timed(unit.fn, _arguments(unit, results))
        finish(name, value, Span(name, unit.stage, 0, t0 - start, t1 - start, cpu))

    def pop_best(local_only: bool = False, workers_only: bool = False) -> str | None:
        candidates = [n for n in ready if not (local_only and not by_name[n].local)
                      and not (workers_only and by_name[n].local)]
        if not candidates:
            return None
        # highest rank first; ties in the order the units were given
        best = max(candidates, key=lambda n: (rank[n], -order[n]))
        ready.remove(best)
        return best

    try:
        if jobs <= 1:
            while (name := pop_best()) is not None:
                run_here(name)
        else:
            executor = _executor(jobs)
            running: dict[Future[Any], str] = {}
            failure: BaseException | None = None
            while True:
                # Keep every worker busy first, then do the local glue while they run (a
                # local unit may make more worker units ready: go round again).
                while failure is None and len(running) < jobs and (name := pop_best(
                        workers_only=True)):
                    unit = by_name[name]
                    running[executor.submit(_timed, unit.fn, _arguments(unit, results))] = name
                if failure is None and (name := pop_best(local_only=True)) is not None:
                    run_here(name)
                    continue
                if not running:
                    break
                done, _ = wait(list(running), return_when=FIRST_COMPLETED)
                for future in done:
                    name = running.pop(future)
                    try:
                        value, t0, t1, cpu, pid = future.result()
                    except BaseException as err:  # noqa: BLE001 - re-raised below
                        failure = failure or err
                        continue
                    if failure is None:
                        finish(name, value, Span(name, by_name[name].stage, pid, t0 - start,
                                                 t1 - start, cpu))
            if failure is not None:
                raise failure
    finally:
        bar.close()
    missing = [u.name for u in units if u.name not in results]
    if missing:
        raise RuntimeError(f"run_graph: {len(missing)} unit(s) never became ready: "
                           f"{', '.join(missing[:5])}")
    return results, sorted(spans, key=lambda s: (s.start_s, s.name))


def stage_times(spans: Sequence[Span]) -> dict[str, tuple[float, float, float]]:
    """Per stage: (first start, last end, CPU seconds of its units), in order of first start.
    Stages overlap when a later one starts before an earlier one is done."""
    out: dict[str, tuple[float, float, float]] = {}
    for s in sorted(spans, key=lambda s: s.start_s):
        if not s.stage:
            continue
        a, b, c = out.get(s.stage, (s.start_s, s.end_s, 0.0))
        out[s.stage] = (min(a, s.start_s), max(b, s.end_s), c + s.cpu_s)
    return out


def _arguments(unit: Unit, results: Mapping[str, Any]) -> tuple[Any, ...]:
    if callable(unit.args):
        return tuple(unit.args(results))
    return tuple(unit.args)


def _timed(fn: Callable[..., Any], args: tuple[Any, ...]) -> tuple[Any, float, float, float,
                                                                   int]:
    """``fn(*args)`` under one BLAS/OpenMP thread: (result, start, end, CPU s, process id)."""
    from threadpoolctl import threadpool_limits

    t0, c0 = time.monotonic(), time.process_time()
    with threadpool_limits(limits=1):
        value = fn(*args)
    return value, t0, time.monotonic(), time.process_time() - c0, os.getpid()


def _executor(jobs: int) -> Any:
    """joblib's reusable process pool of ``jobs`` workers, one thread per library in each (as
    joblib gives a worker when there are as many jobs as cores). joblib's own executor, not
    loky's plain one: the pool is a process-wide singleton, and a later ``joblib.Parallel``
    in this process expects its kind (arguments are pickled whole: ``max_nbytes=None``)."""
    from joblib.executor import get_memmapping_executor
    from joblib.parallel import ParallelBackendBase

    env = {var: "1" for var in ParallelBackendBase.MAX_NUM_THREADS_VARS}
    # a worker idle while this process does local work must not be shut down and restarted,
    # importing everything again
    return get_memmapping_executor(jobs, timeout=600, env=env, max_nbytes=None)
