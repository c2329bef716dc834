"""Extraction from the real ROS 1 bags in ../shared/bags (skipped when the folder is absent).

Neither bag has behavior events, so each test writes a trial table inside the bag's header-stamp
range. Each bag holds one modality only; the trials give rows for that modality's contexts.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import yaml

from ikt_ros.config import load_profile
from ikt_ros.extract import extract_bags
from ikt_ros.io.bags import read_messages
from ikt_ros.io.convert import header_ns

pytestmark = pytest.mark.real_data


def shared_dir() -> Path:
    env = os.environ.get("IKT_SHARED")
    return Path(env) if env else Path(__file__).resolve().parents[2] / "shared"


BAGS = shared_dir() / "bags"
needs_bags = pytest.mark.skipif(not (BAGS / "SOURCES.md").is_file(),
                                reason="../shared/bags is absent")
NS = 1_000_000_000


def _stamps(bag: Path, topic: str) -> np.ndarray:
    return np.array([header_ns(m.msg) for m in read_messages(bag, [topic])], dtype=np.int64)


def _table(path: Path, stamps: np.ndarray, behaviors: list[str], objects: list[str]) -> Path:
    """Equal, touching trials covering the middle 90 % of the stamp range."""
    lo, hi = int(stamps.min()), int(stamps.max())
    margin = (hi - lo) // 20
    edges = np.linspace(lo + margin, hi - margin, len(behaviors) + 1).astype(np.int64)
    rows = ["start_s,end_s,behavior,object,trial"]
    for i, (behavior, obj) in enumerate(zip(behaviors, objects, strict=True)):
        a, b = int(edges[i]), int(edges[i + 1])
        rows.append(f"{a // NS}.{a % NS:09d},{b // NS}.{b % NS:09d},{behavior},{obj},{i}")
    path.write_text("\n".join(rows) + "\n")
    return path


@needs_bags
def test_tiago_wrench_bag(tmp_path: Path) -> None:
    bag = BAGS / "tiago_wrist_ft_wrench.bag"
    stamps = _stamps(bag, "/wrist_right_ft")
    table = _table(tmp_path / "trials.csv", stamps, ["shake", "shake", "drop"],
                   ["red-rice-50g", "blue-pasta-100g", "red-rice-50g"])
    dataset, summary = extract_bags([bag], load_profile("ur5"), trial_table=table,
                                    topics={"wrench": "/wrist_right_ft"})
    assert summary.extracted == 3
    assert [c.key for c in dataset.contexts("ur5")] == ["shake-force", "drop-force"]
    shake = dataset.block("ur5", dataset.contexts("ur5")[0])
    assert shake.X.shape == (2, 30) and np.all(np.isfinite(shake.X))
    assert summary.unrecorded == {"audio": 3, "effort": 3} and not summary.modalities
    assert not summary.failed_messages and not summary.segmentation
    assert summary.bags[0].format == "rosbag1" and summary.bags[0].messages == 576


@needs_bags
def test_ubr1_joint_state_bag(tmp_path: Path) -> None:
    bag = BAGS / "ubr1_calibration_poses_jointstate.bag"
    first = next(iter(read_messages(bag, ["calibration_joint_states"]))).msg
    joints = list(first.name)
    profile_path = tmp_path / "ubr1.yaml"
    profile_path.write_text(yaml.safe_dump({
        "robot": "ubr1",
        "topics": {"joint_states": "calibration_joint_states"},
        "max_trial_s": 600.0,
        "features": {"joints": joints},
    }))
    profile = load_profile(str(profile_path))
    stamps = _stamps(bag, "calibration_joint_states")
    table = _table(tmp_path / "trials.csv", stamps, ["push", "push"],
                   ["green-dices-150g", "yellow-empty-22g"])
    dataset, summary = extract_bags([bag], profile, trial_table=table)
    assert summary.extracted == 2
    block = dataset.block("ubr1", dataset.contexts("ubr1")[0])
    assert [c.key for c in dataset.contexts("ubr1")] == ["push-effort"]
    assert block.X.shape == (2, 10 * len(joints)) and np.all(np.isfinite(block.X))
    assert not summary.failed_messages
    # A snapshot every ~10 s: the segmenter reports gaps, which are information, not loss.
    assert summary.samples["gap_trials.effort"] == 2
