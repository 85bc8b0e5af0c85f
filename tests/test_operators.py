"""Synthetic operators: seeded, distinct, following the world's task, driving like the joystick allows."""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from testbed.cli import cli
from testbed.driving import COMMAND_EVERY, intent_sequence, seed_streams, simulate_trial
from testbed.errors import InputError
from testbed.operators import PROFILES, Clearance, SyntheticOperator, get_profile
from testbed.world import REACH_RADIUS, load_world


@pytest.fixture(scope="module")
def scenario1():
    return load_world("scenario1")


@pytest.fixture(scope="module")
def trials(scenario1):
    """One scenario1 trial per profile (seed 3), without lidar."""
    return {name: simulate_trial(scenario1, name, 3, lidar=False) for name in PROFILES}


def test_at_least_four_named_profiles():
    assert {"p1", "p2", "p3", "p4"} <= set(PROFILES)
    params = [json.dumps({k: v for k, v in p.params().items() if k not in ("name", "description")}, sort_keys=True)
              for p in PROFILES.values()]
    assert len(set(params)) == len(params)


def test_unknown_profile():
    with pytest.raises(InputError, match=r"--operator: unknown operator profile 'zz' \(known: p1, p2, p3, p4\)"):
        get_profile("zz")


def test_simulate_trial_names_its_argument_for_an_unknown_profile():
    with pytest.raises(InputError) as caught:
        simulate_trial("scenario1", "zz", seed=0)
    assert str(caught.value) == "operator: unknown operator profile 'zz' (known: p1, p2, p3, p4)"


@pytest.mark.parametrize("args", [["run", "--world", "scenario1", "--operators", "p1,zz"],
                                  ["compare", "--operators", "zz"],
                                  ["train", "--world", "scenario1", "--operators", "zz"]])
def test_unknown_profile_names_the_option_it_came_from(args):
    result = CliRunner().invoke(cli, args)
    assert isinstance(result.exception, InputError)
    assert str(result.exception) == "--operators: unknown operator profile 'zz' (known: p1, p2, p3, p4)"


def test_same_seed_same_trial(scenario1, trials):
    again = simulate_trial(scenario1, "p1", 3, lidar=False)
    for name in ("pose", "velocity", "true_goal", "cmd_t", "cmd"):
        assert np.array_equal(getattr(again, name), getattr(trials["p1"], name)), name


def test_other_seed_other_trial(scenario1, trials):
    other = simulate_trial(scenario1, "p1", 4, lidar=False)
    n = min(len(other.t), len(trials["p1"].t))
    assert not np.array_equal(other.pose[:n], trials["p1"].pose[:n])


def test_no_global_random_state(scenario1, trials):
    np.random.seed(123)
    state = np.random.get_state()[1].copy()
    import random

    random.seed(5)
    py_state = random.getstate()
    trial = simulate_trial(scenario1, "p1", 3, lidar=False)
    assert np.array_equal(np.random.get_state()[1], state) and random.getstate() == py_state
    assert np.array_equal(trial.pose, trials["p1"].pose)


def test_profiles_drive_differently(trials):
    ends = {name: tuple(t.pose[len(t.t) // 2, :2].round(2)) for name, t in trials.items()}
    assert len(set(ends.values())) == len(ends)
    speeds = {name: np.median(np.hypot(t.velocity[:, 0], t.velocity[:, 1])) for name, t in trials.items()}
    assert speeds["p2"] > speeds["p3"]


def test_scenario1_task_b_then_a_switching_midway(trials):
    for name, trial in trials.items():
        assert trial.goal_sequence == ("b", "a")
        assert trial.meta["end"] == "reached", name
        labels = trial.true_goal
        switch = int(np.argmax(labels == 0))
        assert set(labels[:switch]) == {1} and set(labels[switch:]) == {0}
        # the switch comes when half the path to b is covered (b is 7.6 m away at the start)
        start, at_switch = trial.pose[0, :2], trial.pose[switch, :2]
        b = np.array(trial.goals["b"])
        assert np.hypot(*(at_switch - b)) == pytest.approx(0.5 * np.hypot(*(start - b)), abs=0.5)
        assert np.hypot(*(trial.pose[-1, :2] - np.array(trial.goals["a"]))) < REACH_RADIUS


def test_sequential_goals_on_reach():
    trial = simulate_trial("scenario3", "p1", 0, lidar=False)
    assert trial.goal_sequence == ("a", "b", "c") and trial.meta["end"] == "reached"
    labels = trial.true_goal
    changes = np.flatnonzero(np.diff(labels)) + 1
    assert list(labels[np.r_[0, changes]]) == [0, 1, 2]
    for tick, previous in zip(changes, ("a", "b")):
        assert np.hypot(*(trial.pose[tick, :2] - np.array(trial.goals[previous]))) < REACH_RADIUS


def test_random_task_is_seeded():
    world = load_world("scenario4")
    picks = {intent_sequence(world, seed_streams(s)[1]) for s in range(20)}
    assert all(len(p) == 2 and p[0] != p[1] for p in picks) and len(picks) > 5
    assert intent_sequence(world, seed_streams(7)[1]) == intent_sequence(world, seed_streams(7)[1])


def test_the_world_may_be_a_name_a_path_or_a_path_string(scenario1):
    from pathlib import Path

    path = Path(scenario1.source)
    by_name = simulate_trial("scenario1", "p1", 0, lidar=False, max_time=1.0)
    for world in (path, str(path)):
        trial = simulate_trial(world, "p1", 0, lidar=False, max_time=1.0)
        assert trial.world == "scenario1" and np.array_equal(trial.pose, by_name.pose)


def test_overrides_and_max_time(scenario1):
    trial = simulate_trial(scenario1, "p2", 0, lidar=False, start_pose=(30.0, 6.0, 3.0), goal_sequence=("c",),
                           max_time=4.0)
    assert trial.start_pose == (30.0, 6.0, 3.0) and trial.goal_sequence == ("c",)
    assert trial.meta["end"] == "max_time" and trial.duration == pytest.approx(4.0)
    assert set(trial.true_goal) == {2}
    with pytest.raises(InputError, match="unknown goal"):
        simulate_trial(scenario1, "p2", 0, lidar=False, goal_sequence=("q",), max_time=1.0)


@pytest.mark.parametrize("overrides,message", [
    ({"start_pose": (50.0, 50.0, 0.0)}, r"start_pose: \[50.0, 50.0\] lies outside the arena \[20.0, 2.0\]..\[38"),
    ({"start_pose": (35.5, 6.5, 0.0)}, r"start_pose: \[35.5, 6.5\] lies inside an obstacle or within 0.45 m"),
    ({"start_pose": (20.2, 10.0, 0.0)}, r"start_pose: \[20.2, 10.0\] lies inside .* of an obstacle or wall$"),
    ({"start_pose": (25.0, 8.0, float("nan"))},  # a ValueError from deep in the simulation
     r"start_pose: expected finite numbers \(x, y, yaw\), got \[25.0, 8.0, nan\]$"),
    ({"goal_sequence": ("a", "a")}, r"goal_sequence: goal a twice in a row$"),  # accepted, as worlds.md forbids
    ({"max_time": -5.0}, r"max_time: expected a finite number of seconds > 0, got -5.0$"),
    ({"max_time": 0}, "max_time: .* got 0$"),
    ({"max_time": float("inf")}, "max_time: .* got inf$"),
    ({"max_time": float("nan")}, "max_time: .* got nan$"),
    ({"seed": -1}, r"seed: expected an integer >= 0, got -1$"),
    ({"seed": 4.7}, "seed: .* got 4.7$"),
    ({"seed": True}, "seed: .* got True$"),
])
def test_overrides_are_checked(scenario1, overrides, message):
    args = {"seed": 0, "max_time": 1.0, **overrides}
    with pytest.raises(InputError, match=message):
        simulate_trial(scenario1, "p1", args.pop("seed"), lidar=False, **args)


def test_commands_are_joystick_commands(trials):
    for trial in trials.values():
        ticks = np.round(trial.cmd_t / trial.control_dt).astype(int)
        assert np.array_equal(ticks, np.arange(0, len(trial.t) - 1, COMMAND_EVERY)[: len(ticks)])
        v, w = trial.cmd[:, 0], trial.cmd[:, 1]
        assert v.max() <= 0.5 and w.min() >= -0.9 and w.max() <= 0.9
        # dead zone: no |command| between 0 and what the first axis step past 0.15 gives
        assert not np.any((np.abs(v) > 0) & (np.abs(v) < 0.5 * (round(0.15 * 127 + 0.5) / 127 - 0.15) / 0.85 - 1e-12))


def test_starts_standing_then_drives_near_full_speed(trials):
    for name, trial in trials.items():
        p = get_profile(name)
        speed = np.hypot(trial.velocity[:, 0], trial.velocity[:, 1])
        assert np.all(speed[: int(p.start_delay[0] / trial.control_dt)] < 0.05), name
        assert 0.42 < np.median(speed) <= 0.5, name
        assert np.mean(speed < 0.05) < 0.1, name


def test_indications_are_off_by_default_and_point_at_goals(scenario1, trials):
    assert all(t.events == () for t in trials.values())
    trial = simulate_trial(scenario1, "p1", 3, lidar=False, indications=True)
    assert [e[1:] for e in trial.events] == [scenario1.goals["b"], scenario1.goals["a"]]
    assert trial.events[0][0] == 0.0 and trial.events[1][0] > 0.0
    assert np.array_equal(trial.pose, trials["p1"].pose)


class _FlatMaps:
    """Open ground with the goals of a test, for the operator on its own."""

    def __init__(self, goals):
        from testbed.maps import rasterise

        self.goals = goals
        world = load_world("scenario1")
        self.grid = rasterise(world, 0.05)

    def route(self, goal, x, y):
        return np.array([[x, y], self.goals[goal]])


def _pause_rate(goals, n=100_000):
    op = SyntheticOperator(get_profile("p3"), _FlatMaps(goals), np.random.default_rng(0), 0.04)
    op.goal = 0
    count = 0
    for k in range(n):
        op.last_pause = -math.inf
        count += op._hesitates(10.0 + k * 0.04, 28.0, 5.0, math.pi / 2)
    return count / (n * 0.04) * 60.0


def test_hesitation_is_likelier_between_look_alike_goals():
    apart = _pause_rate({"a": (28.0, 12.0), "b": (36.0, 5.5)})
    alike = _pause_rate({"a": (28.0, 12.0), "b": (28.6, 12.5)})
    p3 = get_profile("p3")
    assert apart == pytest.approx(p3.hesitation_rate, rel=0.3)
    assert alike == pytest.approx(p3.hesitation_rate + p3.ambiguity_rate, rel=0.2)


def test_clearance_pushes_points_off_obstacle_edges(scenario1):
    from testbed.maps import maps_for

    clearance = Clearance.of(maps_for(scenario1).grid)
    # the cylinder at (35.5, 6.5) r 0.5 is inflated to 0.95: a point just outside moves away
    moved = clearance.push(np.array([[35.5 - 0.97, 6.5]]))
    assert moved[0, 0] < 35.5 - 0.97 - 0.2 and abs(moved[0, 1] - 6.5) < 0.05
    assert clearance.straight(np.array([30.0, 6.0]), np.array([30.0, 10.0]))
    assert not clearance.straight(np.array([33.0, 6.5]), np.array([37.0, 6.5]))


def test_via_points_vary_the_route_within_the_detour_budget():
    from dataclasses import replace

    from testbed.maps import maps_for

    world = load_world("scenario2")
    maps = maps_for(world)
    start = world.start.pose
    direct = maps.path_lengths(start[0], start[1])[2]
    firsts = set()
    for seed in range(12):
        op = SyntheticOperator(get_profile("p3"), maps, np.random.default_rng(seed), 0.04)
        op.set_goal(2, start, 0.0)
        assert op.cum[-1] <= direct * (1 + get_profile("p3").detour) + 0.3  # route length vs budget
        firsts.add(tuple(op.route[1].round(2)))
    assert len(firsts) > 6
    op = SyntheticOperator(replace(get_profile("p3"), detour=0.0), maps, np.random.default_rng(0), 0.04)
    op.set_goal(2, start, 0.0)
    assert op.route[0].tolist() == list(start[:2]) and len(op.route) == len(maps.route("c", start[0], start[1]))


def test_a_drawn_start_is_never_within_reach_of_the_first_goal():
    """training2's start jitter covers goals: a start drawn there ended a one-goal trial at tick
    0, and `testbed record` wrote a bag with no commands that replay refused."""
    from testbed.driving import plan_trial
    from testbed.maps import maps_for
    from testbed.sim import sample_start

    world = load_world("training2")
    maps = maps_for(world)
    redrawn = []
    for seed in range(1500):
        _, start, sequence = plan_trial(world, seed)
        first = world.goals[sequence[0]]
        assert math.dist(start[:2], first) >= REACH_RADIUS
        if math.dist(sample_start(world, seed_streams(seed)[0], maps)[:2], first) < REACH_RADIUS:
            redrawn.append(seed)  # its first draw was within reach
    assert redrawn
    trial = simulate_trial(world, "p1", redrawn[0], lidar=False)
    assert len(trial.cmd_t) > 0 and trial.duration > 1.0


def test_drawn_starts_never_land_in_a_pocket_no_goal_can_be_reached_from():
    """A sealed box inside the start jitter: 31 % of the draws landed in it, and those
    operators drove into its walls until the time limit."""
    from testbed.maps import maps_for
    from testbed.sim import sample_start
    from testbed.world import parse_world

    walls = [((3.0, 5.5), (3.0, 0.2)), ((3.0, 2.5), (3.0, 0.2)), ((1.5, 4.0), (0.2, 3.0)), ((4.5, 4.0), (0.2, 3.0))]
    pocket = parse_world({"name": "pocket", "arena": {"min": [0, 0], "max": [12, 8]},
                          "obstacles": [{"type": "box", "center": list(c), "size": list(d)} for c, d in walls],
                          "goals": {"a": [10.0, 6.0], "b": [10.0, 2.0]},
                          "start": {"pose": [6.0, 4.0, 0.0], "jitter": [4.0, 0.5, 3.14]}}, "pocket.yaml")
    maps = maps_for(pocket)
    rng = np.random.default_rng(0)
    starts = [sample_start(pocket, rng, maps) for _ in range(300)]
    assert all(maps.reachable(g, x, y) for x, y, _ in starts for g in "ab")
    assert min(x for x, _, _ in starts) > 4.5  # none in the box (x 1.5-4.5), which the jitter spans


def test_a_start_pose_override_cut_off_from_the_goal_is_refused():
    from testbed.world import parse_world

    split = parse_world({"name": "split", "arena": {"min": [0, 0], "max": [10, 8]},
                         "obstacles": [{"type": "box", "center": [5.0, 4.0], "size": [0.3, 8.0]}],
                         "goals": {"a": [1.5, 6.0], "b": [2.0, 1.5]}, "start": {"pose": [3.0, 4.0, 0.0]}},
                        "split.yaml")
    assert simulate_trial(split, "p1", 0, lidar=False, max_time=2.0, start_pose=(2.5, 4.0, 0.0)).t.size
    with pytest.raises(InputError, match=r"start_pose: goal \w is not reachable from \[8.0, 4.0\]"):
        simulate_trial(split, "p1", 0, lidar=False, max_time=2.0, start_pose=(8.0, 4.0, 0.0))


@pytest.mark.parametrize("task, refused", [({"goals": ["a", "b"]}, True), ({"goals": ["a", "c"]}, False),
                                           ({"random": 2}, True), ({"random": 1}, False)])
def test_goals_within_reach_of_each_other_are_refused_where_a_trial_goes_between_them(tmp_path, task, refused):
    """A task [a, b] with b 0.36 m from a ran: the robot reached b as it reached a and spent its
    "b" leg turning on the spot. Goals that no trial goes between may stay close."""
    import yaml

    doc = {"name": "close", "arena": {"min": [0, 0], "max": [10, 8]},
           "goals": {"a": [5.0, 4.0], "b": [5.0, 4.36], "c": [8.0, 7.0]}, "start": {"pose": [1.0, 4.0, 0.0]},
           "task": task}
    path = tmp_path / "close.yaml"
    path.write_text(yaml.safe_dump(doc))
    proc = subprocess.run([sys.executable, "-m", "testbed", "run", "--world", str(path), "-e", "uniform", "--operators",
                           "p1", "--trials-per-operator", "1", "--quiet"], capture_output=True, text=True, timeout=300)
    if refused:
        assert (proc.returncode, proc.stderr) == (2, f"testbed: error: {path}: goals.b: 0.36 m from goal a, within "
                                                     "the reach radius (0.7 m): a trial that goes from one to the "
                                                     "other reaches both at once\n")
    else:
        assert proc.returncode == 0, proc.stderr


def test_a_fixed_start_within_reach_of_a_first_goal_is_refused_before_any_trial(tmp_path):
    """`record --trials 6` wrote 4 bags, then stopped at the trial that began with that goal."""
    import subprocess
    import sys

    import yaml

    doc = {"name": "near", "arena": {"min": [0, 0], "max": [10, 8]},
           "goals": {"a": [1.5, 4.0], "b": [8.0, 4.0], "c": [8.0, 7.0]}, "start": {"pose": [1.0, 4.0, 0.0]}}
    path = tmp_path / "near.yaml"
    path.write_text(yaml.safe_dump(doc))
    message = (f"testbed: error: {path}: start.pose: [1.0, 4.0] lies within the reach radius (0.7 m) of goal a, "
               "which a trial can begin with: it would end before it began\n")
    out = tmp_path / "out"
    for args in (["record", "--world", str(path), "--trials", "6", "--no-scan", "--out", str(out), "--quiet"],
                 ["run", "--world", str(path), "-e", "nearest", "--out", str(out), "--quiet"],
                 ["compare", "--world", str(path), "-e", "nearest", "-e", "uniform", "--out", str(out), "--quiet"]):
        proc = subprocess.run([sys.executable, "-m", "testbed", *args], capture_output=True, text=True)
        assert proc.returncode == 2 and proc.stderr == message, (args, proc.stderr)
        assert not out.exists()
    doc["start"]["jitter"] = [0.05, 0.0, 0.0]  # every draw still within reach
    path.write_text(yaml.safe_dump(doc))
    proc = subprocess.run([sys.executable, "-m", "testbed", "record", "--world", str(path), "--trials", "6",
                           "--no-scan", "--out", str(out), "--quiet"], capture_output=True, text=True)
    assert proc.returncode == 2 and "start.pose: [1.0, 4.0] (+- [0.05, 0.0]) lies within the reach radius" in proc.stderr
    assert not out.exists()
    doc["start"]["jitter"] = [0.0, 0.0, 0.0]
    doc["task"] = {"goals": ["b", "a"]}  # a comes second: trials start by driving away from it
    path.write_text(yaml.safe_dump(doc))
    proc = subprocess.run([sys.executable, "-m", "testbed", "record", "--world", str(path), "--trials", "1",
                           "--no-scan", "--out", str(out), "--quiet"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


def test_back_ups_from_an_obstacle_are_counted_and_the_run_says_so(tmp_path):
    """In unseen4, p2's fifth trial of seed 0 noses into rack 2 and backs up 18 times (38 s of
    contact); a clean trial backs up never."""
    import subprocess
    import sys

    from testbed.runner import trial_seed

    unseen4 = load_world("unseen4")
    assert simulate_trial(unseen4, "p2", trial_seed(0, "p2", 4), lidar=False).meta["backups"] == 18
    assert simulate_trial(unseen4, "p2", trial_seed(0, "p2", 0), lidar=False).meta["backups"] == 0
    r = subprocess.run([sys.executable, "-m", "testbed", "run", "--world", "unseen4", "-e", "uniform", "--operators",
                        "p2", "--trials-per-operator", "5", "--quiet"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert r.stderr.splitlines() == [
        "testbed: unseen4: in 2 of 5 trials the operator backed up from an obstacle it was pressed against 2 or more "
        "times (p2-04 18x, p2-02 2x); see docs/operators.md"]


@pytest.mark.parametrize("args, message", [(["--seeds", "0"], "--seeds and --jobs take 1 or more"),
                                           (["--profiles", "p9"], "unknown profile 'p9' (profiles: p1, p2, p3, p4)")])
def test_the_calibration_tool_refuses_what_it_cannot_drive(args, message):
    """--seeds 0 was a traceback (nothing to summarise), an unknown profile one from deep inside."""
    done = subprocess.run([sys.executable, "tools/calibrate_operators.py", *args], capture_output=True, text=True,
                          timeout=60, cwd=Path(__file__).parent.parent)
    assert done.returncode == 2 and done.stderr.splitlines()[-1] == f"calibrate_operators.py: error: {message}"


def test_the_training_backups_tool_counts_the_plans_back_ups():
    """docs/operators.md quotes its full-size table; at 4 trials per world, training2's second
    trial (p2's, as p1-p4 take turns) backs up 4 times."""
    done = subprocess.run([sys.executable, "tools/training_backups.py", "--trials", "4", "--jobs", "1"],
                          capture_output=True, text=True, timeout=300, cwd=Path(__file__).parent.parent)
    assert done.returncode == 0, done.stderr
    rows = done.stdout.splitlines()
    assert rows[0].startswith("| mloii-bayes, seed 0 | trials | backing up |") and len(rows) == 5
    assert rows[3] == "| training2 | 4 | 1 | 1 | 1 p2 4x 64 s |"
