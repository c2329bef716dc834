"""The unit graph: dependencies, longest-path-first order, units added on the way, timeline."""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import numpy as np
import pytest

from ikt_ros.evaluation.graph import Unit, ranks, run_graph, stage_times


def _add(*values: int) -> int:
    return sum(values)


def _matmul_sum(seed: int) -> float:
    """Some BLAS work whose result must not depend on the process it ran in."""
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(300, 300))
    return float(np.linalg.eigvalsh(a @ a.T).sum())


def _fail() -> None:
    raise ValueError("unit failed on purpose")


def _take(names: Sequence[str], *first: Any) -> Any:
    def args(results: dict[str, Any]) -> tuple[Any, ...]:
        return (*first, *(results[n] for n in names))
    return args


def test_ranks_add_the_most_expensive_chain_below_each_unit() -> None:
    units = [Unit("a", _add, cost=1.0), Unit("b", _add, deps=("a",), cost=5.0),
             Unit("c", _add, deps=("a",), cost=2.0), Unit("d", _add, deps=("b", "c"), cost=1.0)]
    assert ranks(units) == {"a": 7.0, "b": 6.0, "c": 3.0, "d": 1.0}
    with pytest.raises(ValueError, match="unknown unit 'x'"):
        ranks([Unit("a", _add, deps=("x",))])
    with pytest.raises(ValueError, match="cycle"):
        ranks([Unit("a", _add, deps=("b",)), Unit("b", _add, deps=("a",))])
    with pytest.raises(ValueError, match="same name"):
        ranks([Unit("a", _add), Unit("a", _add)])


def test_one_job_runs_the_longest_remaining_chain_first_and_passes_results() -> None:
    seen: list[str] = []
    units = [
        Unit("short", _add, (1,), cost=1.0),
        Unit("long", _add, (2,), cost=3.0),
        Unit("after long", _add, _take(("long",), 10), deps=("long",), cost=2.0),
        Unit("both", _add, _take(("short", "after long")), deps=("short", "after long")),
    ]
    results, spans = run_graph(units, jobs=1, progress=False,
                               on_done=lambda name, _: seen.append(name) or None)
    assert seen == ["long", "after long", "short", "both"]
    assert results == {"short": 1, "long": 2, "after long": 12, "both": 13}
    assert [s.worker for s in spans] == [0, 0, 0, 0]
    assert all(s.end_s >= s.start_s >= 0 for s in spans)


def test_units_added_by_on_done_join_the_graph() -> None:
    def more(name: str, result: Any) -> list[Unit]:
        if name != "plan":
            return []
        # work whose shape a result decides; one of them needs a finished unit only
        return [Unit(f"part {i}", _add, _take(("plan",), i), deps=("plan",), stage="work")
                for i in range(result)] + [
            Unit("sum", _add, _take(tuple(f"part {i}" for i in range(result))),
                 deps=tuple(f"part {i}" for i in range(result)), stage="work")]

    for jobs in (1, 2):
        results, spans = run_graph([Unit("plan", _add, (3,), stage="plan")], jobs=jobs,
                                   progress=False, on_done=more)
        assert results["sum"] == 3 + 4 + 5
        assert set(stage_times(spans)) == {"plan", "work"}
        first, _, _ = stage_times(spans)["work"]
        assert first >= stage_times(spans)["plan"][1]


def test_two_workers_give_the_results_of_one_and_record_where_units_ran() -> None:
    units = [Unit(f"u{i}", _matmul_sum, (i,), cost=float(i), stage="s") for i in range(4)]
    one, _ = run_graph(units, jobs=1, progress=False)
    two, spans = run_graph(units, jobs=2, progress=False)
    assert one == two  # bit for bit: one BLAS thread per unit wherever it runs
    assert {s.name for s in spans} == set(one)
    assert all(s.worker not in (0, os.getpid()) for s in spans)
    assert all(s.cpu_s > 0 for s in spans)


def test_local_units_run_here_between_worker_units() -> None:
    units = [Unit("w", _add, (1,)), Unit("here", _add, _take(("w",), 1), deps=("w",),
                                         local=True),
             Unit("w2", _add, _take(("here",)), deps=("here",))]
    results, spans = run_graph(units, jobs=2, progress=False)
    assert results == {"w": 1, "here": 2, "w2": 2}
    assert {s.name: s.worker == 0 for s in spans} == {"w": False, "here": True, "w2": False}


def test_joblib_parallel_still_works_after_a_graph_in_the_same_process() -> None:
    from ikt_ros.evaluation.runner import run_units

    run_graph([Unit("a", _matmul_sum, (1,)), Unit("b", _matmul_sum, (2,))], jobs=2,
              progress=False)
    # computed here with this process's BLAS threads, in the workers with one: the last digit
    # may differ (the point is that the workers answer at all)
    assert run_units(_matmul_sum, [(1,), (2,)], jobs=2, progress=False) == pytest.approx(
        [_matmul_sum(1), _matmul_sum(2)], rel=1e-12)


def test_a_failing_unit_stops_the_run_with_its_error() -> None:
    units = [Unit("bad", _fail), Unit("after", _add, deps=("bad",))]
    for jobs in (1, 2):
        with pytest.raises(ValueError, match="on purpose"):
            run_graph(units, jobs=jobs, progress=False)
