"""The third simulated robot (fetch): its profile, its sensors, and a short session end to end."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ikt_ros.cli import main
from ikt_ros.config import find_config_file, load_profile, parse_yaml, validate_profile_dict
from ikt_ros.dataset import FeatureDataset
from ikt_ros.records import Context
from ikt_ros.sim.robots import SIM_ROBOTS, sim_robot
from ikt_ros.sim.session import simulate_trials

OBJECTS = ["red-marbles-100g", "blue-empty-22g", "green-rice-150g"]


def test_profile_is_valid_and_names_the_arm() -> None:
    path = find_config_file("fetch")
    profile = validate_profile_dict(parse_yaml(path.read_text(), str(path)), str(path))
    assert profile.name == "fetch" and "fetch" in SIM_ROBOTS
    assert len(profile.joints) == sim_robot(profile).n_joints == 7
    assert profile.topics.wrench == "/wrist_ft/wrench"
    assert main(["profile", "check", str(path)]) == 0


def test_effort_is_a_held_low_rate_estimate_the_others_are_not() -> None:
    """Fetch repeats each effort estimate for 4 samples (25 Hz at 100 Hz); Baxter never does."""
    fetch = simulate_trials("fetch", OBJECTS[:1], ["pick"], trials=1)[0]
    changes = np.any(np.diff(fetch.effort, axis=0) != 0, axis=1)
    assert 0.2 <= changes.mean() <= 0.26
    assert not np.any(changes[np.arange(changes.size) % 4 != 3])  # only at the refreshes
    baxter = simulate_trials("baxter", OBJECTS[:1], ["pick"], trials=1)[0]
    assert np.any(np.diff(baxter.effort, axis=0) != 0, axis=1).mean() > 0.9


def test_wrist_sensor_is_cleaner_than_estimated_wrenches() -> None:
    """Static hold: the real F/T sensor's noise is a fraction of Baxter's and UR5's estimate,
    and its reading follows the load without the estimators' pose error."""
    std = {r: np.median([t.force.std(axis=0).max() for t in
                         simulate_trials(r, OBJECTS, ["hold"], trials=2)])
           for r in ("fetch", "baxter", "ur5")}
    assert std["fetch"] < 0.3 * min(std["baxter"], std["ur5"]), std
    means = [np.linalg.norm(np.mean([t.force.mean(axis=0) for t in
                                     simulate_trials("fetch", [name], ["hold"], trials=3)],
                                    axis=0) - sim_robot("fetch").sensors.force_bias)
             for name in ("blue-empty-22g", "blue-rice-100g", "blue-rice-150g")]
    assert np.all(np.diff(means) > 0.3), means  # 0.5 kg more is ~0.5 N more per 50 g


def test_short_session_simulates_and_extracts(tmp_path: Path) -> None:
    """ikt simulate -> bag -> ikt extract: every context of every object, features finite."""
    bag, ds = tmp_path / "bag", tmp_path / "ds"
    assert main(["simulate", "--robot", "fetch", "--object-list", str(_list(tmp_path)),
                 "--trials", "2", "--behaviors", "grasp", "shake", "drop", "-o", str(bag)]) == 0
    assert main(["extract", str(bag), "--robot", "fetch", "-o", str(ds), "--no-progress"]) == 0
    dataset = FeatureDataset.load(ds)
    assert dataset.robots == ["fetch"]
    assert dataset.objects("fetch") == sorted(OBJECTS)
    keys = {c.key for c in dataset.contexts("fetch")}
    assert keys == {f"{b}-{m}" for b in ("grasp", "shake", "drop")
                    for m in ("audio", "effort", "force")}
    block = dataset.block("fetch", Context("shake", "effort"))
    assert block.X.shape == (6, 70) and np.all(np.isfinite(block.X))


def test_sim_robot_refuses_a_fetch_profile_with_the_wrong_joints(tmp_path: Path) -> None:
    from ikt_ros.errors import ConfigError

    text = find_config_file("fetch").read_text()
    assert ", wrist_roll_joint]" in text
    path = tmp_path / "fetch.yaml"
    path.write_text(text.replace(", wrist_roll_joint]", "]"))
    with pytest.raises(ConfigError, match="6 joints listed but the simulated fetch arm has 7"):
        sim_robot(load_profile(str(path)))


def _list(tmp_path: Path) -> Path:
    path = tmp_path / "objects.txt"
    path.write_text("\n".join(OBJECTS) + "\n")
    return path
