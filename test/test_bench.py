"""``ikt bench --quick``: every key present, finite and positive, and sane relationships.

No measured value is hard-coded: the machine may be slow or shared; only relationships that
hold by construction are checked (p99 >= p50, the Nystroem fit faster than the exact one where
it is an approximation, the naive references slower than the product, ...).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest

from ikt_ros.bench.runner import TARGETS, check_targets
from ikt_ros.cli import main

KEYS = (
    "predict_latency_ms_p50", "predict_latency_ms_p99", "extract_latency_ms_p50",
    "extract_latency_ms_p99", "replay_speed_x_realtime", "kema_fit_s_n1900",
    "kema_fit_s_n20000_approx", "kema_speedup_vs_dense_eig", "peak_rss_mb_1min_stream",
    "peak_rss_mb_1h_stream", "peak_rss_ratio_long_vs_1min", "edn_ms_per_epoch_cpu",
    "edn_fit_s_1000_epochs_cpu", "sweep_parallel_speedup", "extract_speedup_vs_naive",
    "bare_decode_speed_x_realtime", "replay_vs_bare_decode_ratio", "extract_speed_x_realtime",
    "extract_no_batch_speed_x_realtime", "extract_vs_bare_decode_ratio", "extract_batch_speedup",
)


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    out = tmp_path_factory.mktemp("bench") / "bench.json"
    assert main(["bench", "--quick", "--no-progress", "--json", str(out)]) == 0
    document: dict[str, Any] = json.loads(out.read_text(encoding="utf-8"))
    return document


@pytest.mark.slow
def test_every_key_is_finite_and_positive(report: dict[str, Any]) -> None:
    for key in KEYS:
        value = report[key]
        assert isinstance(value, (int, float)) and math.isfinite(value) and value > 0, key
    assert math.isfinite(report["kema_approx_accuracy_drop_points"])  # may be <= 0
    assert report["quick"] is True
    assert report["details"]["memory"]["long_stream_minutes"] == 10.0


@pytest.mark.slow
def test_relationships(report: dict[str, Any]) -> None:
    assert report["predict_latency_ms_p99"] >= report["predict_latency_ms_p50"]
    assert report["extract_latency_ms_p99"] >= report["extract_latency_ms_p50"]
    kema = report["details"]["kema"]
    shared = str(kema["largest_shared_n"])
    assert kema["fit_s"]["nystroem"][shared] < kema["fit_s"]["exact"][shared]
    assert kema["dense_reference"][str(kema["reference_n"])]["finite_eigenvalues"] < \
        kema["reference_n"]  # the dense pencil is singular: most eigenvalues are not finite
    assert report["kema_speedup_vs_dense_eig"] > 1
    latency = report["details"]["latency"]
    assert latency["naive_extract_ms"]["max_abs_difference_to_product"] < 1e-4
    assert report["extract_speedup_vs_naive"] > 1
    assert report["details"]["sweep"]["results_identical"] is True
    replay = report["details"]["replay"]
    assert replay["predictions"] == replay["session"]["trials"] > 0
    assert replay["extracted_trials"] == replay["session"]["trials"]
    assert report["replay_vs_bare_decode_ratio"] == pytest.approx(
        report["bare_decode_speed_x_realtime"] / report["replay_speed_x_realtime"], rel=0.05)
    memory = report["details"]["memory"]
    assert memory["long"]["records"] > 5 * memory["short"]["records"]
    edn = report["details"]["edn"]["cpu"]["fit_s"]
    assert edn["40"] > edn["5"]


@pytest.mark.slow
def test_machine_date_and_targets(report: dict[str, Any]) -> None:
    machine = report["machine"]
    assert machine["cpu_count"] >= 1 and machine["python"] and machine["numpy"]
    assert machine["torch"] and "date" in report
    targets = report["targets"]
    assert set(targets) == {t.key for t in TARGETS}
    for key, target in targets.items():
        if key == "full_protocol_minutes":
            assert target["status"] == "not run"
            continue
        assert target["status"] in ("PASS", "FAIL")
        assert target["passed"] is (target["status"] == "PASS")
        assert target["value"] == report[key] and target["limit"] > 0
    assert report["all_targets_pass"] == all(t["status"] != "FAIL" for t in targets.values())


def test_check_fails_on_a_missed_target(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    fake = {"predict_latency_ms_p99": 9.0, "replay_speed_x_realtime": 350.0}

    def run_bench(**_: Any) -> dict[str, Any]:
        report: dict[str, Any] = {"quick": True, "measurements": ["latency"], "elapsed_s": 1.0,
                                  "machine": {"usable_cpus": 2, "load_average_before": [0.0],
                                              "load_average_after": [0.0]}, **fake}
        report["targets"] = check_targets(report, {})
        report["all_targets_pass"] = False
        return report

    monkeypatch.setattr("ikt_ros.bench.runner.run_bench", run_bench)
    assert main(["bench", "--quick", "--only", "latency"]) == 0
    assert main(["bench", "--quick", "--only", "latency", "--check"]) == 1
    targets = check_targets(fake, {})
    assert targets["predict_latency_ms_p99"]["status"] == "FAIL"
    assert targets["replay_speed_x_realtime"]["status"] == "PASS"
    assert targets["kema_fit_s_n1900"]["status"] == "not run"


def test_bad_options_are_config_errors(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "--only", "nothing"]) == 2
    assert main(["bench", "--only", "protocol"]) == 2
    assert "--full-protocol" in capsys.readouterr().err


@pytest.mark.parametrize("n_classes", [4, 12])
def test_vectorised_svm_scores_match_sklearn(n_classes: int) -> None:
    """The pair-vectorised SVM the latency numbers rely on, dense (<= 10) and sparse paths."""
    import numpy as np
    from sklearn.svm import SVC

    from ikt_ros.svm import SvmState, ovr_scores

    rng = np.random.default_rng(n_classes)
    X = rng.normal(size=(40 * n_classes, 5))
    y = rng.integers(0, n_classes, X.shape[0])
    X[:, 0] += y
    svc = SVC(gamma="scale").fit(X, y)
    state = SvmState.from_svc(svc)
    for rows in (1, 30):
        Xt = rng.normal(size=(rows, 5))
        np.testing.assert_allclose(ovr_scores(state, Xt), svc.decision_function(Xt), atol=1e-10)
