"""Bad models and requests: malformed bundle manifests, hostile pickles, bad service requests.

Tampered, truncated, other-version and other-feature-configuration bundles are covered by
test_bundle.py; bad ``/predict_properties`` requests by test_nodes.py (see docs/faults.md).
"""

from __future__ import annotations

import json
import pickle
import shutil
from pathlib import Path
from typing import Any

import pytest
import test_nodes_support as support
from faults_support import reseal

from ikt_ros import cli
from ikt_ros.bundle import load_bundle
from ikt_ros.errors import BundleError, DatasetError, UnsafePickleError
from ikt_ros.io.upstream import safe_load_pickle
from ikt_ros.nodes.transfer_node import GIVEN, TransferNode
from ikt_ros.records import TrialFeatures
from ikt_ros.runtime import messages
from ikt_ros.runtime.interfaces import trial_features_msg
from ikt_ros.runtime.offline import OfflineHost


@pytest.fixture(scope="session")
def bundle_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return support.synthetic_bundle(tmp_path_factory.getbasetemp())


def _copy_with(bundle: Path, tmp_path: Path, edit: Any) -> Path:
    copy = tmp_path / "bundle"
    shutil.copytree(bundle, copy)
    manifest = json.loads((copy / "manifest.json").read_text())
    edit(manifest)
    (copy / "manifest.json").write_text(json.dumps(manifest))
    return reseal(copy)


@pytest.mark.parametrize(("edit", "match"), [
    (lambda m: m.update(tasks=["weight"]), "inconsistent bundle"),
    (lambda m: m.update(tasks={"weight": {"classes": [], "contexts": []}}), "inconsistent"),
    (lambda m: m.update(feature_config=[1, 2]), "inconsistent bundle"),
    (lambda m: m.pop("feature_config_hash"), "inconsistent bundle"),
    (lambda m: m.update(classifier="quantum"), "inconsistent bundle"),
    (lambda m: m["files"].update({"..": "0" * 64}), "invalid file name"),
    (lambda m: m["files"].update({"a\u0000b": "0" * 64}), "invalid file name"),
    (lambda m: m["files"].update({"missing.npz": "0" * 64}), "missing.npz: cannot read"),
    (lambda m: m.update(files=["arrays.npz"]), "lists no arrays.npz"),
])
def test_malformed_manifest_is_a_bundle_error(bundle_dir: Path, tmp_path: Path, edit: Any,
                                              match: str) -> None:
    with pytest.raises(BundleError, match=match):
        load_bundle(_copy_with(bundle_dir, tmp_path, edit))


def test_cut_or_absurd_manifest_is_a_bundle_error(bundle_dir: Path, tmp_path: Path) -> None:
    copy = tmp_path / "bundle"
    shutil.copytree(bundle_dir, copy)
    text = (copy / "manifest.json").read_text()
    (copy / "manifest.json").write_text(text[: len(text) // 2])
    reseal(copy)
    with pytest.raises(BundleError, match=r"manifest.json: unreadable manifest"):
        load_bundle(copy)
    (copy / "manifest.json").write_text("[" * 100_000 + "]" * 100_000)  # absurd nesting
    reseal(copy)
    with pytest.raises(BundleError, match=r"manifest.json: unreadable|not an ikt_ros.bundle"):
        load_bundle(copy)


def test_transfer_node_with_a_tampered_bundle_keeps_running(bundle_dir: Path,
                                                            tmp_path: Path) -> None:
    copy = tmp_path / "bundle"
    shutil.copytree(bundle_dir, copy)
    arrays = copy / "arrays.npz"
    arrays.write_bytes(arrays.read_bytes()[:-10])  # truncated in transfer
    host = OfflineHost(parameters={"transfer_node": {"bundle_path": str(copy)}})
    node = host.add_node(TransferNode)
    status = node.health.publish().status[0]
    assert status.level == status.ERROR and "SHA-256 mismatch" in status.message
    config = support.profile().features
    record = TrialFeatures(robot="ur5", behavior="shake", object_label="", trial=0,
                           start_ns=0, end_ns=10**9,
                           features={m: [0.0] * d for m, d in config.dims().items()})
    srv = messages.get_service("ikt_ros_msgs/srv/PredictProperties", "offline")
    req = messages.new_message(srv.Request)
    req.mode = GIVEN
    req.features = trial_features_msg(record, config)
    response = host.call_service("/predict_properties", req)
    assert not response.success and "no bundle loaded" in response.message
    # a good bundle set at run time is taken; the node never stopped
    (result,) = host.set_parameters("transfer_node", {"bundle_path": str(bundle_dir)})
    assert result.successful
    assert host.call_service("/predict_properties", req).success


class _Hostile:
    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[object, tuple[str]]:
        import os

        return (os.system, (f"touch {self.marker}",))


class _Eval:
    def __reduce__(self) -> tuple[object, tuple[str]]:
        return (eval, ("1 + 1",))


@pytest.mark.parametrize("kind", ["system", "eval", "nested"])
def test_hostile_pickle_via_the_cli_exits_4_and_runs_nothing(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], kind: str) -> None:
    marker = tmp_path / "ran"
    payload: Any = {"system": _Hostile(marker), "eval": _Eval(),
                    "nested": {"shake": {"force": [{0: _Hostile(marker)}]}}}[kind]
    evil = tmp_path / "data.bin"
    evil.write_bytes(pickle.dumps(payload))
    with pytest.raises(UnsafePickleError):
        safe_load_pickle(evil)
    code = cli.main(["import-upstream", str(evil), "--metadata", str(evil), "--robot", "ur5",
                     "-o", str(tmp_path / "out")])
    assert code == UnsafePickleError.exit_code == 4
    err = capsys.readouterr().err
    assert "nothing was executed" in err and "data.bin" in err
    assert not marker.exists() and not (tmp_path / "out").exists()


def test_memo_bomb_pickle_is_refused_before_unpickling(tmp_path: Path) -> None:
    # PROTO 4, EMPTY_DICT, LONG_BINPUT 2**31 - 1, STOP: the C unpickler would size its memo
    # to billions of entries; the opcode check refuses the file first.
    bomb = tmp_path / "bomb.bin"
    bomb.write_bytes(b"\x80\x04}r\xff\xff\xff\x7f.")
    with pytest.raises(DatasetError, match=r"bomb.bin: not a readable pickle \(memo index "
                                           r"2147483647"):
        safe_load_pickle(bomb)
    plain = tmp_path / "plain.bin"
    plain.write_bytes(pickle.dumps({"a": [1, 2, {"b": (3, 4)}]}, protocol=2))
    assert safe_load_pickle(plain) == {"a": [1, 2, {"b": (3, 4)}]}
