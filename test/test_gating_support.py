"""Which classes the target's objects let out-of-fold evidence test (ikt_ros.gating.support),
and where a user reads it: the bundle manifest, ``ikt train``'s notes, transfer_node's log."""

from __future__ import annotations

import logging
from pathlib import Path

import pytest
import test_nodes_support as support

from ikt_ros.bundle import load_bundle
from ikt_ros.gating.support import ClassSupport, class_support, support_notes
from ikt_ros.nodes.transfer_node import TransferNode
from ikt_ros.runtime.offline import OfflineHost

WEIGHTS = ("100g", "150g", "22g", "50g")
# the unbalanced demo target of docs/simulator.md ("Noticed in session 12"), by weight
UNBALANCED = [*(f"o{i}-buttons-150g" for i in range(5)), *(f"p{i}-rice-50g" for i in range(3)),
              "q-pasta-22g", "r-dices-100g"]


def test_classes_with_fewer_than_two_objects_are_untested() -> None:
    s = class_support(UNBALANCED, "weight", WEIGHTS)
    assert s is not None
    assert dict(s.objects_per_class) == {"100g": 1, "150g": 5, "22g": 1, "50g": 3}
    assert (s.tested, s.single, s.absent) == (["150g", "50g"], ["100g", "22g"], [])
    note = s.note()
    assert note is not None
    assert "tests 2 of 4 classes" in note and "150g (5), 50g (3)" in note
    assert "100g, 22g (one target object each)" in note


def test_the_note_names_objects_to_explore_for_the_untested_classes() -> None:
    s = class_support(UNBALANCED, "weight", WEIGHTS)
    assert s is not None
    note = s.note(["z-rice-22g", "y-rice-22g", "x-rice-22g", "w-rice-150g", "v-pasta-100g"])
    assert str(note).endswith("Candidates: 100g: v-pasta-100g; 22g: x-rice-22g, y-rice-22g.")
    assert "Candidates" not in str(s.note(["w-rice-150g"]))  # a tested class is not suggested


def test_the_short_note_is_one_line_naming_the_untested_classes() -> None:
    s = class_support(UNBALANCED, "weight", WEIGHTS)
    assert s is not None and str(s.short_note()).startswith(
        "weight: 100g, 22g have fewer than two target objects")
    one = class_support([*UNBALANCED[:9], "s-rice-22g"], "weight", WEIGHTS)  # only 100g
    assert one is not None and "weight: 100g has fewer" in str(one.short_note())
    assert str(one.short_note()).endswith("not tested on it (manifest class_support)")
    balanced = class_support(UNBALANCED[:5] + UNBALANCED[:5], "weight", ("150g",))
    assert balanced is not None and balanced.short_note() is None


def test_a_class_no_target_object_has_is_named_absent() -> None:
    s = class_support(UNBALANCED[:8], "weight", WEIGHTS)
    assert s is not None and s.absent == ["100g", "22g"] and s.single == []
    assert "100g, 22g (no target object)" in str(s.note())


def test_a_balanced_target_has_nothing_to_report() -> None:
    objects = [f"{c}{i}-empty-{w}" for i in range(2) for c, w in zip("abcd", WEIGHTS, strict=True)]
    s = class_support(objects, "weight", WEIGHTS)
    assert s is not None and s.note() is None and s.tested == list(WEIGHTS)


def test_identity_and_old_manifests() -> None:
    assert class_support(UNBALANCED, "object", sorted(UNBALANCED)) is None
    assert support_notes({}) == []  # a bundle written before class_support existed
    for bad in ([1], {"weight": [1]}, {"weight": {"objects_per_class": {"50g": "two"}}},
                {"weight": {"objects_per_class": [1, 2]}}):
        assert support_notes({"class_support": bad}) == []  # advice never breaks a load
    doc = class_support(UNBALANCED, "weight", WEIGHTS).to_dict()  # type: ignore[union-attr]
    assert ClassSupport.from_dict("weight", doc).to_dict() == doc
    assert support_notes({"class_support": {"weight": doc}}) == [
        class_support(UNBALANCED, "weight", WEIGHTS).note()]  # type: ignore[union-attr]


@pytest.fixture(scope="module")
def bundle_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return support.sim_bundle(tmp_path_factory.mktemp("support"))


def test_the_manifest_and_the_node_log_name_the_untested_classes(
        bundle_dir: Path, caplog: pytest.LogCaptureFixture) -> None:
    """The nodes' test bundle: 4 objects, one per weight and per content class."""
    manifest = load_bundle(bundle_dir).manifest
    stored = manifest["class_support"]
    assert set(stored) == {"weight", "content"}
    assert stored["weight"]["single"] == sorted(stored["weight"]["objects_per_class"])
    assert sum(stored["weight"]["objects_per_class"].values()) == len(support.OBJECTS)
    with caplog.at_level(logging.WARNING, logger="ikt_ros.node.transfer_node"):
        OfflineHost(parameters={"transfer_node": {"bundle_path": str(bundle_dir)}}).add_node(
            TransferNode)
    warned = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    weights = ", ".join(stored["weight"]["single"])
    assert f"bundle {bundle_dir}: weight: {weights} have fewer than two target objects" \
        in warned[0]
    assert any(m.startswith(f"bundle {bundle_dir}: content:") for m in warned)
    assert all(len(m) < 260 for m in warned)  # one log line each
