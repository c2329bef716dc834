"""Several --source datasets (robots) at once: ikt train / evaluate, the manifest, the errors,
and transfer_node loading a two-source bundle."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import synthetic_dataset

from ikt_ros.bundle import load_bundle
from ikt_ros.catalogue import catalogue, parse_object
from ikt_ros.cli import main
from ikt_ros.dataset import FeatureDataset, merge
from ikt_ros.records import Context
from ikt_ros.transfer import RobotContext, TransferOptions, train_transfer

FORCE, AUDIO, EFFORT = (Context("hold", m) for m in ("force", "audio", "effort"))
OBJECTS = list(catalogue())[:40]


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A target and two source robots sharing structure, not feature spaces, saved to disk."""
    base = tmp_path_factory.mktemp("multi")
    made = {
        "tgt": synthetic_dataset("tgt", objects=OBJECTS, behaviors=("hold",), joints=3, seed=2,
                                 mixing_seed=22),
        "srcA": synthetic_dataset("srcA", objects=OBJECTS, behaviors=("hold",), joints=4,
                                  seed=1, mixing_seed=11),
        "srcB": synthetic_dataset("srcB", objects=OBJECTS, behaviors=("hold",), joints=5,
                                  seed=3, mixing_seed=33),
        # another dataset of robot srcA (a second session)
        "srcA2": synthetic_dataset("srcA", objects=OBJECTS, behaviors=("hold",), joints=4,
                                   seed=9, mixing_seed=11),
        # a robot that never handled a 150 g object
        "light": synthetic_dataset("light", objects=[o for o in OBJECTS
                                                     if parse_object(o).weight != "150g"],
                                   behaviors=("hold",), joints=4, seed=4, mixing_seed=44),
    }
    paths = {}
    for name, ds in made.items():
        paths[name] = ds.save(base / name)
    shutil.copytree(paths["srcA"], base / "srcA-copy")
    paths["srcA-copy"] = base / "srcA-copy"
    return paths


def _sha(path: Path) -> str:
    return str(json.loads((path / "index.json").read_text())["arrays_sha256"])


def test_train_two_source_datasets_each_with_its_context(data: dict[str, Path],
                                                         tmp_path: Path) -> None:
    rc = main(["train", "--target", str(data["tgt"]), "--source", str(data["srcA"]),
               "--source", str(data["srcB"]), "--source-context", "hold-force",
               "--source-context", "hold-audio", "--target-context", "hold-effort",
               "--method", "kema", "--task", "weight", "--target-objects", "8",
               "-o", str(tmp_path / "b")])
    assert rc == 0
    bundle = load_bundle(tmp_path / "b")
    manifest = bundle.manifest
    assert manifest["source_robot"] == "srcA+srcB"
    a, b = manifest["sources"]
    assert (a["robot"], b["robot"]) == ("srcA", "srcB")
    assert a["dataset_sha256"] == _sha(data["srcA"]) and b["dataset_sha256"] == _sha(data["srcB"])
    assert a["contexts"] == {"hold-effort": ["hold-force"]}
    assert b["contexts"] == {"hold-effort": ["hold-audio"]}
    assert a["objects"] == b["objects"] == sorted(OBJECTS)
    ctx = manifest["tasks"]["weight"]["contexts"]["hold-effort"]
    assert ctx["source_context"] == "srcA/hold-force+srcB/hold-audio"
    kema = bundle.models["weight"].projections["hold-effort"]
    assert kema.kema.n_domains_ == 3 and kema.target_domain == 2

    # the bundle is the model train_transfer builds over the merged sources
    target = FeatureDataset.load(data["tgt"])
    source = merge([FeatureDataset.load(data["srcA"]), FeatureDataset.load(data["srcB"])])
    pairs = [((RobotContext("srcA", FORCE), RobotContext("srcB", AUDIO)), EFFORT)]
    model = train_transfer(TransferOptions(method="kema", task="weight"), target, "tgt",
                           manifest["target_objects"], pairs, source=source,
                           source_robot="srcA", source_objects=sorted(OBJECTS))
    X = target.block("tgt", EFFORT).X[:30]
    np.testing.assert_allclose(bundle.models["weight"].predict_proba({"hold-effort": X}),
                               model.predict_proba({"hold-effort": X}), atol=1e-9)
    # and its recogniser learnt from both sources' rows and the target's
    n_rows = len(model.recognizer.classifiers_["hold-effort"].oof_proba_)
    assert n_rows == 2 * 40 * 5 + 8 * 5


def test_edn_trains_one_network_per_source_robot(data: dict[str, Path]) -> None:
    target = FeatureDataset.load(data["tgt"])
    source = merge([FeatureDataset.load(data["srcA"]), FeatureDataset.load(data["srcB"])])
    pairs = [((RobotContext("srcA", EFFORT), RobotContext("srcB", EFFORT)), EFFORT)]
    model = train_transfer(TransferOptions(method="edn", task="weight", edn_epochs=5), target,
                           "tgt", OBJECTS[:8], pairs, source=source, source_robot="srcA",
                           source_objects=OBJECTS)
    edns = model.generators["hold-effort"]
    assert isinstance(edns, list) and len(edns) == 2
    # each maps its own robot's effort rows (4 and 5 joints: 40 and 50 features) to the
    # target's 30
    for edn, robot, dim in zip(edns, ("srcA", "srcB"), (40, 50), strict=True):
        rows = source.block(robot, EFFORT).X[:3]
        assert rows.shape[1] == dim
        assert np.asarray(edn.transform(rows)).shape == (3, 30)


def test_train_without_contexts_pairs_every_shared_context(data: dict[str, Path],
                                                           tmp_path: Path) -> None:
    rc = main(["train", "--target", str(data["tgt"]), "--source", str(data["srcA"]),
               "--source", str(data["srcB"]), "--method", "gated", "--task", "weight,content",
               "--target-objects", "8", "-o", str(tmp_path / "b")])
    assert rc == 0
    manifest = load_bundle(tmp_path / "b").manifest
    for task in ("weight", "content"):
        contexts = manifest["tasks"][task]["contexts"]
        assert set(contexts) == {"hold-audio", "hold-effort", "hold-force"}
        assert contexts["hold-force"]["source_context"] == "srcA/hold-force+srcB/hold-force"
    assert manifest["sources"][1]["contexts"]["hold-audio"] == ["hold-audio"]


def test_evaluate_two_sources(data: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "r.json"
    rc = main(["evaluate", "--target", str(data["tgt"]), "--source", str(data["srcA"]),
               "--source", str(data["srcB"]), "--source-context", "hold-audio",
               "--target-context", "hold-effort", "--task", "weight",
               "--methods", "baseline,kema", "--counts", "4,6", "--repeats", "2",
               "--jobs", "1", "--backend", "sequential", "--seed", "3", "--quiet",
               "--json", str(out)])
    assert rc == 0
    report = json.loads(out.read_text())
    assert report["source_robot"] == "srcA+srcB"
    assert report["pairs"] == ["srcA/hold-audio+srcB/hold-audio->hold-effort"]
    assert [s["robot"] for s in report["sources"]] == ["srcA", "srcB"]
    assert report["sources"][0]["dataset_sha256"] == _sha(data["srcA"])
    assert report["sources"][0]["n_objects"] == 40
    for count in ("4", "6"):
        assert 0.0 <= report["methods"]["kema"][count]["mean"] <= 100.0
        assert len(report["methods"]["kema"][count]["per_fold"]) == 2


@pytest.mark.parametrize(
    ("sources", "extra", "code", "message"),
    [
        (["srcA", "srcA-copy"], [], 2, "the same dataset"),
        (["srcA", "srcA2"], [], 2, "both are robot 'srcA'"),
        (["srcA", "srcB"], ["--source-context", "hold-force", "--source-context",
                            "shake-audio", "--target-context", "hold-effort"],
         12, r"source 2 \(.*srcB, robot srcB\) has no shake-audio features"),
        (["srcA", "srcB"], ["--source-context", "hold-force", "--source-context", "hold-audio",
                            "--source-context", "hold-audio", "--target-context", "hold-effort"],
         2, "--source-context given 3 times for 2 --source datasets"),
        (["srcA", "light"], [], 2, "robot light.*no objects of weight class.*150g"),
        (["srcA", "srcB"], ["--source-context", "hold-force"], 12, "give both"),
    ],
)
def test_mismatched_sources_are_refused(data: dict[str, Path], tmp_path: Path,
                                        capsys: pytest.CaptureFixture[str], sources: list[str],
                                        extra: list[str], code: int, message: str) -> None:
    args = ["train", "--target", str(data["tgt"]), "--method", "kema", "--task", "weight",
            "--target-objects", "8", "-o", str(tmp_path / "b"), *extra]
    for name in sources:
        args += ["--source", str(data[name])]
    assert main(args) == code
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert re.search(message, err), err


# -- transfer_node loads a two-source bundle trained on simulated robots ----------------------


@pytest.fixture(scope="module")
def sim_bundle(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """ur5 <- baxter + fetch, shake only, 8 objects x 2 trials: simulated, extracted, trained."""
    base = tmp_path_factory.mktemp("sim3")
    for robot in ("ur5", "baxter", "fetch"):
        assert main(["simulate", "--robot", robot, "--objects", "8", "--trials", "2",
                     "--behaviors", "shake", "--seed", "1", "-o", str(base / f"{robot}.bag")]) == 0
        assert main(["extract", str(base / f"{robot}.bag"), "--robot", robot, "-o",
                     str(base / robot), "--no-progress"]) == 0
    assert main(["train", "--target", str(base / "ur5"), "--source", str(base / "baxter"),
                 "--source", str(base / "fetch"), "--method", "kema", "--task",
                 "weight,content", "-o", str(base / "bundle")]) == 0
    return base / "bundle", base / "ur5"


def test_transfer_node_loads_a_two_source_bundle(sim_bundle: tuple[Path, Path]) -> None:
    from ikt_ros.config import load_profile
    from ikt_ros.nodes.transfer_node import GIVEN, TransferNode
    from ikt_ros.records import TrialFeatures
    from ikt_ros.runtime import messages
    from ikt_ros.runtime.interfaces import trial_features_msg
    from ikt_ros.runtime.offline import OfflineHost

    bundle_path, ur5 = sim_bundle
    host = OfflineHost(parameters={"transfer_node": {"bundle_path": str(bundle_path)}})
    node: Any = host.add_node(TransferNode)
    assert node.bundle is not None
    assert [s["robot"] for s in node.bundle.manifest["sources"]] == ["baxter", "fetch"]
    dataset = FeatureDataset.load(ur5)
    config = load_profile("ur5").features
    name = dataset.objects("ur5")[0]
    vectors = {}
    for modality in ("audio", "effort", "force"):
        block = dataset.block("ur5", Context("shake", modality))
        vectors[modality] = block.X[list(block.objects).index(name)]
    record = TrialFeatures(robot="ur5", behavior="shake", object_label=name, trial=0,
                           start_ns=1_000_000_000, end_ns=3_000_000_000, features=vectors)
    srv = messages.get_service("ikt_ros_msgs/srv/PredictProperties", "offline")
    req = messages.new_message(srv.Request)
    req.mode = GIVEN
    req.features = trial_features_msg(record, config)
    response = host.call_service("/predict_properties", req)
    assert response.success, response.message
    expected = load_bundle(bundle_path).predict("shake", vectors,
                                                config_hash=config.config_hash())
    got = {p.property: p for p in response.prediction.properties}
    assert set(got) == {"weight", "content"}
    for task, est in got.items():
        assert est.label == expected[task].label
        assert est.probability == pytest.approx(expected[task].probability, abs=1e-6)
    contexts = load_bundle(bundle_path).manifest["tasks"]["weight"]["contexts"]
    assert contexts["shake-audio"]["source_context"] == "baxter/shake-audio+fetch/shake-audio"
