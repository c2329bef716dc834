"""The simulator's physics: determinism, stream shapes and rates, and the physical effects."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy import signal

from ikt_ros.catalogue import CONTENTS, catalogue, parse_object
from ikt_ros.errors import ConfigError
from ikt_ros.records import BEHAVIORS
from ikt_ros.sim.behaviors import NOMINAL_DURATION_S, plan_trial, trial_motion
from ikt_ros.sim.kinematics import cross3, forward, jacobian, joint_torques
from ikt_ros.sim.objects import object_physics
from ikt_ros.sim.physics import haptics
from ikt_ros.sim.robots import sim_robot
from ikt_ros.sim.session import (
    SimSegment,
    read_object_list,
    select_objects,
    simulate,
    simulate_trials,
)

ROBOTS = ("baxter", "ur5", "fetch")


def _segments(robot: str, objects: list[str], behaviors: list[str], trials: int = 1,
              seed: int = 0) -> list[SimSegment]:
    return list(simulate(robot, objects, behaviors, trials, seed))


# -- determinism -------------------------------------------------------------------------------


@pytest.mark.parametrize("robot", ROBOTS)
def test_same_seed_same_streams(robot: str) -> None:
    objects = ["red-marbles-100g", "blue-empty-22g"]
    a = _segments(robot, objects, ["shake", "drop"], seed=4)
    b = _segments(robot, objects, ["shake", "drop"], seed=4)
    for x, y in zip(a, b, strict=True):
        for name in ("joint_t_ns", "position", "velocity", "effort", "force", "torque", "audio"):
            np.testing.assert_array_equal(getattr(x, name), getattr(y, name), err_msg=name)
    c = _segments(robot, objects, ["shake", "drop"], seed=5)
    assert not np.array_equal(a[0].effort, c[0].effort)
    assert not np.array_equal(a[0].audio, c[0].audio)


def test_trial_does_not_depend_on_the_rest_of_the_session() -> None:
    alone = simulate_trials("ur5", ["green-rice-150g"], ["hold"], trials=2, seed=2)
    mixed = simulate_trials("ur5", ["blue-pasta-50g", "green-rice-150g"], ["hold"], 2, seed=2)
    for a, b in zip(alone, mixed[2:], strict=True):
        np.testing.assert_allclose(a.effort, b.effort)
        np.testing.assert_allclose(a.force, b.force)
        np.testing.assert_array_equal(a.audio, b.audio)


# -- shapes, rates, stamps ---------------------------------------------------------------------


@pytest.mark.parametrize(("robot", "joints", "rate"),
                         [("baxter", 7, 100), ("ur5", 6, 125), ("fetch", 7, 100)])
def test_stream_shapes_and_rates(robot: str, joints: int, rate: int) -> None:
    model = sim_robot(robot)
    segments = _segments(robot, ["white-dices-50g"], list(BEHAVIORS))
    assert [s.behavior for s in segments] == list(BEHAVIORS)
    previous_stop = segments[0].start_ns
    for s in segments:
        duration = (s.stop_ns - s.start_ns) / 1e9
        assert s.joint_names == model.profile.joints
        assert s.position.shape == s.velocity.shape == s.effort.shape
        assert s.effort.shape == (round(duration * rate), joints)
        assert s.force.shape == s.torque.shape == (round(duration * rate), 3)
        assert s.audio.dtype == np.int16 and s.audio.size == round(duration * 16000)
        assert s.audio_rate_hz == 16000
        assert np.all(np.diff(s.joint_t_ns) == 10**9 // rate)
        assert s.start_ns == previous_stop  # continuous streams, no overlap
        previous_stop = s.stop_ns
        trial_s = (s.end_ns - s.start_ns) / 1e9
        assert 1.4 <= trial_s <= 4.0
        assert abs(trial_s - NOMINAL_DURATION_S[s.behavior]) < 0.1 * NOMINAL_DURATION_S[s.behavior]
        assert 0.4 <= (s.stop_ns - s.end_ns) / 1e9 <= 0.6  # the gap
        trial = s.to_trial()
        assert trial.effort.shape[0] == round(trial_s * rate)
        assert trial.audio.size == round(trial_s * 16000)
        assert trial.effort_t_ns[0] == s.start_ns and trial.effort_t_ns[-1] < s.end_ns
        assert np.all(np.isfinite(trial.effort)) and np.all(np.isfinite(trial.force))
    start, end = segments[0].events()
    assert (start.phase.name, end.phase.name) == ("START", "END")
    assert start.object_label == "white-dices-50g" and start.trial == 0


def test_ur5_effort_is_current_baxter_effort_is_torque() -> None:
    """Real ranges: UR5 currents are a few A, Baxter torques tens of N m."""
    ur5 = _segments("ur5", ["red-rice-150g"], ["hold"])[0]
    baxter = _segments("baxter", ["red-rice-150g"], ["hold"])[0]
    assert 0.5 < np.abs(ur5.effort).max() < 5.0
    assert 10.0 < np.abs(baxter.effort).max() < 80.0


# -- physics ----------------------------------------------------------------------------------


def test_statics_match_the_jacobian_transpose() -> None:
    model = sim_robot("baxter")
    q = model.poses["up"]
    state = forward(model.chain, q[None, :])
    force = np.array([[0.3, -0.5, -1.2]])
    tau = joint_torques(state, state.tool_pos, force)[0]
    np.testing.assert_allclose(tau, -jacobian(model.chain, q)[:3].T @ force[0], atol=1e-12)


@pytest.mark.parametrize("robot", ROBOTS)
def test_workspace_poses_reach_their_targets(robot: str) -> None:
    model = sim_robot(robot)
    ws = model.workspace
    grasp = forward(model.chain, model.poses["grasp"][None, :]).tool_pos[0]
    up = forward(model.chain, model.poses["up"][None, :]).tool_pos[0]
    np.testing.assert_allclose(grasp, ws.grasp_point, atol=1e-4)
    np.testing.assert_allclose(up - grasp, [0.0, 0.0, ws.lift_m], atol=1e-4)
    assert grasp[2] > ws.table_z


@pytest.mark.parametrize("robot", ROBOTS)
def test_hold_effort_and_force_follow_mass(robot: str) -> None:
    """Same trial plan, four masses: the load on the lift joint grows strictly with mass."""
    model = sim_robot(robot)
    rate = model.rate_hz("joint_states")
    names = ["blue-empty-22g", "blue-rice-50g", "blue-rice-100g", "blue-rice-150g"]
    plan = plan_trial(model, object_physics(names[0]), "hold", 0, seed=0)
    efforts, forces, masses = [], [], []
    for name in names:
        obj = object_physics(name)
        motion = trial_motion(model, obj, plan, rate)
        streams, _ = haptics(model, obj, plan, motion, rate, np.random.default_rng(0))
        efforts.append(streams.effort[:, 1].mean())  # shoulder lift / s1
        forces.append(np.linalg.norm(streams.force.mean(axis=0) - model.sensors.force_bias))
        masses.append(obj.mass_kg)
    assert np.all(np.diff(masses) > 0)
    assert np.all(np.diff(np.abs(efforts)) > 0), efforts
    # Session level too (different trials: pose, grip and bias variation), 5-trial means.
    means = []
    for name in names:
        trials = simulate_trials(robot, [name], ["hold"], trials=5, seed=0)
        means.append(np.mean([t.effort[:, 1].mean() for t in trials]))
    assert np.all(np.diff(np.abs(means)) > 0), means


def _change_point(x: np.ndarray) -> int:
    """Index splitting ``x`` into two parts with the most different means (a step detector)."""
    n = x.size
    k = np.arange(1, n)
    csum = np.cumsum(x)[:-1]
    diff = csum / k - (x.sum() - csum) / (n - k)
    return int(k[np.argmax(np.abs(diff) * np.sqrt(k * (n - k)))])


@pytest.mark.parametrize("robot", ROBOTS)
def test_drop_releases_the_load_mid_trial(robot: str) -> None:
    changes = {}
    for name in ("yellow-nutsandbolts-150g", "yellow-empty-22g"):
        trial = simulate_trials(robot, [name], ["drop"], trials=1, seed=1)[0]
        n = trial.force.shape[0]
        # The gripper points down: the weight acts along the sensor's z axis.
        before = trial.force[: int(0.35 * n), 2].mean()
        after = trial.force[int(0.65 * n) :, 2].mean()
        changes[name] = abs(before - after)
        if "150g" in name:
            weight = object_physics(name).mass_kg * 9.81
            assert changes[name] == pytest.approx(weight, rel=0.3)
            # The load vanishes between 40 % and 60 % of the trial, in force and in effort.
            assert 0.4 < _change_point(trial.force[:, 2]) / n < 0.6
            if robot != "fetch":  # fetch's effort estimate is too noisy to see 1.5 N go
                assert 0.4 < _change_point(trial.effort[:, 1]) / n < 0.6
    assert changes["yellow-empty-22g"] < 0.5 * changes["yellow-nutsandbolts-150g"]


def _band_levels(audio: np.ndarray, fs: int = 16000) -> np.ndarray:
    """Log power (dB) in 12 log-spaced bands between 200 Hz and 8 kHz."""
    f, psd = signal.welch(audio.astype(float), fs=fs, nperseg=1024)
    edges = np.geomspace(200, 8000, 13)
    return np.array([10 * np.log10(psd[(f >= lo) & (f < hi)].mean() + 1e-20)
                     for lo, hi in itertools.pairwise(edges)])


@pytest.mark.parametrize("robot", ROBOTS)
def test_shake_audio_depends_on_contents(robot: str) -> None:
    names = ["green-empty-22g"] + [f"green-{c}-100g" for c in CONTENTS]
    trials = simulate_trials(robot, names, ["shake"], trials=3, seed=0)
    levels = {n: np.mean([_band_levels(t.audio) for t in trials if t.object_label == n], axis=0)
              for n in names}
    empty = levels["green-empty-22g"]
    for name in names[1:]:
        assert (levels[name] - empty).max() > 3.0, name  # every content is heard over the motors
    for i, a in enumerate(names[1:]):
        for b in names[i + 2:]:
            assert np.abs(levels[a] - levels[b]).max() > 2.0, (a, b)  # and they sound different
    high = slice(9, 12)  # about 3.5-8 kHz: rice's hiss, not the buttons' soft clicks
    rice, buttons = levels["green-rice-100g"], levels["green-buttons-100g"]
    assert (rice[high] - buttons[high]).mean() > 3.0
    # Marbles hit harder than rice: more energy and sharper peaks.
    marbles = [t.audio for t in trials if t.object_label == "green-marbles-100g"]
    rices = [t.audio for t in trials if t.object_label == "green-rice-100g"]
    assert np.mean([np.std(m.astype(float)) for m in marbles]) > np.mean(
        [np.std(r.astype(float)) for r in rices])


@pytest.mark.parametrize("robot", ROBOTS)
def test_shake_is_scripted_same_cycles_every_trial(robot: str) -> None:
    """The shake frequency follows the trial's speed factor: the temporal bins see the same
    phase of the shake in every trial (the content's slosh survives the bin means)."""
    model = sim_robot(robot)
    obj = object_physics("green-marbles-100g")
    plans = [plan_trial(model, obj, "shake", trial, seed) for trial in range(6) for seed in (0, 1)]
    cycles = np.array([p.shake_hz * p.duration_s for p in plans])
    assert len({p.duration_s for p in plans}) > 1  # the speed factor varies ...
    assert np.ptp(cycles) / cycles.mean() < 0.03  # ... the number of cycles hardly does
    assert abs(cycles.mean() / (model.shake_hz * NOMINAL_DURATION_S["shake"]) - 1.0) < 0.01


def test_moved_contents_are_heard_held_ones_are_not() -> None:
    """Picking makes contents settle audibly; a still, held object's contents are silent."""
    names = ["red-nutsandbolts-150g", "red-empty-22g"]
    trials = simulate_trials("ur5", names, ["pick", "hold"], trials=3, seed=0)

    def high_band(label: str, behavior: str) -> float:
        return float(np.mean([_band_levels(t.audio)[9:12].mean() for t in trials
                              if t.object_label == label and t.behavior == behavior]))

    # Picking makes the filled object louder than holding it, by more than it does the empty one
    # (the motors' and room's share of the difference is the same for both).
    filled = high_band(names[0], "pick") - high_band(names[0], "hold")
    empty = high_band(names[1], "pick") - high_band(names[1], "hold")
    assert filled - empty > 3.0, (filled, empty)


def test_drop_impact_loudness_follows_mass() -> None:
    names = ["white-pasta-50g", "white-pasta-150g"]
    trials = simulate_trials("ur5", names, ["drop"], trials=3, seed=0)
    peak = {n: np.mean([np.abs(t.audio).max() for t in trials if t.object_label == n])
            for n in names}
    assert peak["white-pasta-150g"] > 1.3 * peak["white-pasta-50g"]


def test_objects_are_the_same_on_both_robots() -> None:
    for name in ("red-rice-100g", "blue-empty-22g"):
        assert object_physics(name, 3) == object_physics(name, 3)
        assert object_physics(name, 3) != object_physics(name, 4)
    # The session seed draws trials, not objects: the same object in sessions of two seeds.
    a = simulate_trials("ur5", ["red-rice-100g"], ["hold"], trials=1, seed=1)[0]
    b = simulate_trials("ur5", ["red-rice-100g"], ["hold"], trials=1, seed=2)[0]
    c = simulate_trials("ur5", ["red-rice-100g"], ["hold"], trials=1, seed=1, world_seed=5)[0]
    assert not np.array_equal(a.effort, b.effort)
    assert not np.array_equal(a.effort, c.effort)
    empty = object_physics("blue-empty-22g")
    assert empty.content is None and empty.content_kg == 0.0
    assert 0.020 < empty.mass_kg < 0.024


# -- objects and options -----------------------------------------------------------------------


def test_select_objects_is_balanced_and_seeded() -> None:
    assert select_objects("all") == catalogue()
    for n in (7, 19, 30):
        chosen = select_objects(n, seed=3)
        assert len(chosen) == n == len(set(chosen))
        infos = [parse_object(x) for x in chosen]
        assert {i.content for i in infos} == {*CONTENTS, "empty"}
        assert {i.weight for i in infos} == {"22g", "50g", "100g", "150g"}
        assert chosen == select_objects(n, seed=3)
    assert {parse_object(x).weight for x in select_objects(4, 9)} == {"22g", "50g", "100g", "150g"}
    assert select_objects(10, 1) != select_objects(10, 2)
    for bad in (0, 96, "many"):
        with pytest.raises(ConfigError):
            select_objects(bad)


def test_read_object_list(tmp_path) -> None:  # type: ignore[no-untyped-def]
    path = tmp_path / "novel.txt"
    path.write_text("# novel objects\nred-rice-100g\n\nblack-beans-80g  # not in the catalogue\n")
    assert read_object_list(path) == ("red-rice-100g", "black-beans-80g")
    trial = simulate_trials("baxter", ["black-beans-80g"], ["shake"], trials=1)[0]
    assert trial.object_label == "black-beans-80g" and trial.audio.size > 0
    path.write_text("red-rice-100g\nnot-an-object\n")
    with pytest.raises(ConfigError, match=":2:"):
        read_object_list(path)
    with pytest.raises(ConfigError):
        read_object_list(tmp_path / "missing.txt")


@pytest.mark.parametrize(
    "kwargs",
    [
        {"objects": []},
        {"objects": ["red-rice-100g", "red-rice-100g"]},
        {"objects": ["rice"]},
        {"behaviors": ["look"]},
        {"behaviors": []},
        {"trials": 0},
    ],
)
def test_bad_arguments_raise_config_error(kwargs: dict[str, object]) -> None:
    args: dict[str, object] = {"objects": ["red-rice-100g"], "behaviors": ["hold"], "trials": 1}
    args.update(kwargs)
    with pytest.raises(ConfigError):
        next(simulate("ur5", **args))  # type: ignore[arg-type]


def test_unknown_robot_raises_config_error() -> None:
    with pytest.raises(ConfigError):
        sim_robot("pr2")


def test_cross3_is_np_cross_bit_for_bit() -> None:
    rng = np.random.default_rng(8)
    a = rng.normal(size=(50, 4, 3)) * 10.0 ** rng.integers(-8, 8, (50, 4, 3))
    b = rng.normal(size=(50, 1, 3))
    for x, y in ((a, b), (b, a), (a[:, 0], b[:, 0]), (a[3, 2], a), (a[:, :2], b[:, :1])):
        got, want = cross3(x, y), np.cross(x, y)
        assert got.shape == want.shape and got.tobytes() == want.tobytes()
