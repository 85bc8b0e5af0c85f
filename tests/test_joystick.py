"""The joystick model and the arrow-key mapping of `testbed drive`."""

import pytest

from testbed.joystick import (KEY_DOWN, KEY_LEFT, KEY_RIGHT, KEY_UP, Joystick, StickConfig, axes_to_twist,
                              dead_zone, key_axes, quantise)


def test_key_codes_are_pybullets():
    import pybullet as p
    assert (KEY_LEFT, KEY_RIGHT, KEY_UP, KEY_DOWN) == (p.B3G_LEFT_ARROW, p.B3G_RIGHT_ARROW,
                                                       p.B3G_UP_ARROW, p.B3G_DOWN_ARROW)


@pytest.mark.parametrize("keys, twist", [
    (set(), (0.0, 0.0)),
    ({KEY_UP}, (0.5, 0.0)),
    ({KEY_DOWN}, (-0.5, 0.0)),
    ({KEY_LEFT}, (0.0, 0.9)),
    ({KEY_RIGHT}, (0.0, -0.9)),
    ({KEY_UP, KEY_LEFT}, (0.5, 0.9)),
    ({KEY_DOWN, KEY_RIGHT}, (-0.5, -0.9)),
    ({KEY_UP, KEY_DOWN}, (0.0, 0.0)),
    ({KEY_LEFT, KEY_RIGHT, KEY_UP}, (0.5, 0.0)),
    ({ord("a"), KEY_UP}, (0.5, 0.0)),
])
def test_arrow_keys_give_the_stock_teleop_twist(keys, twist):
    assert axes_to_twist(*key_axes(keys), StickConfig()) == twist


def test_key_axes_are_unit_deflections():
    assert key_axes({KEY_UP, KEY_RIGHT}) == (1.0, -1.0)


def test_dead_zone_zeroes_small_axes_and_keeps_full_range():
    assert dead_zone(0.149, 0.15) == 0.0
    assert dead_zone(-0.1, 0.15) == 0.0
    assert dead_zone(0.15, 0.15) == 0.0
    assert dead_zone(1.0, 0.15) == 1.0
    assert dead_zone(-1.0, 0.15) == -1.0
    assert dead_zone(0.575, 0.15) == pytest.approx(0.5)


def test_quantise_rounds_to_levels_and_clips():
    assert quantise(0.5 / 127 + 1e-9, 127) == 1 / 127
    assert quantise(3.0, 127) == 1.0
    assert quantise(-3.0, 127) == -1.0
    assert quantise(0.3, 127) == round(0.3 * 127) / 127


def test_axes_to_twist_scales():
    assert axes_to_twist(1.0, -1.0) == (0.5, -0.9)
    assert axes_to_twist(0.1, 0.1) == (0.0, 0.0)
    v, w = axes_to_twist(0.6, 0.6)
    assert v == pytest.approx(0.5 * (round(0.6 * 127) / 127 - 0.15) / 0.85)
    assert w == pytest.approx(0.9 * (round(0.6 * 127) / 127 - 0.15) / 0.85)


def test_joystick_is_rate_limited():
    stick = Joystick(StickConfig(max_rate=5.0))
    v, _ = stick.move(1.0, 0.0, 0.04)  # 5 units/s for 0.04 s: the stick only gets to 0.2
    assert stick.linear == pytest.approx(0.2)
    assert v == axes_to_twist(0.2, 0.0)[0]
    for _ in range(4):
        v, w = stick.move(1.0, 0.0, 0.04)
    assert (v, w) == (0.5, 0.0)
    stick.move(-1.0, 0.0, 0.04)
    assert stick.linear == pytest.approx(0.8)


def test_stick_config_validates():
    with pytest.raises(ValueError):
        StickConfig(dead_zone=1.0)
    with pytest.raises(ValueError):
        StickConfig(levels=0)
    for rate in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError):
            StickConfig(max_rate=rate)


def test_drive_without_a_display_exits_2(tmp_path):
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    proc = subprocess.run([sys.executable, "-m", "testbed", "drive", "--world", "scenario1", "--out", str(tmp_path)],
                          capture_output=True, text=True, env=env)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "testbed: error: drive: no display ($DISPLAY is not set): the PyBullet GUI needs one "
        "(use 'testbed record' for synthetic operators)"]
    assert list(tmp_path.iterdir()) == []
    proc = subprocess.run([sys.executable, "-m", "testbed", "drive", "--world", "nowhere"], capture_output=True,
                          text=True, env=env)
    assert (proc.returncode, proc.stderr.split(" (known")[0]) == (2, "testbed: error: --world: unknown world 'nowhere'")


def test_drive_with_a_display_nobody_serves_exits_2(tmp_path):
    """PyBullet printed its X errors and exited 1 for a $DISPLAY without a server."""
    import os
    import subprocess
    import sys

    from testbed.commands.drive import x_display_problem

    free = next(n for n in range(900, 1000) if not os.path.exists(f"/tmp/.X11-unix/X{n}"))
    env = dict(os.environ, DISPLAY=f":{free}")
    proc = subprocess.run([sys.executable, "-m", "testbed", "drive", "--world", "scenario1", "--out", str(tmp_path)],
                          capture_output=True, text=True, env=env, timeout=60)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr == (f"testbed: error: drive: cannot open the display $DISPLAY=':{free}': no X server answers "
                           "there (Connection refused): the PyBullet GUI needs one (use 'testbed record' for "
                           "synthetic operators)\n")
    assert list(tmp_path.iterdir()) == []
    assert x_display_problem("garbage") == "not an X display name (expected [host]:N, e.g. :0)"


def test_an_x_server_socket_that_answers_is_a_display(tmp_path, monkeypatch):
    import socket

    from testbed.commands import drive

    real_connect = socket.socket.connect
    listening = socket.socket(socket.AF_UNIX)
    listening.bind(str(tmp_path / "X5"))
    listening.listen(1)
    monkeypatch.setattr(socket.socket, "connect", lambda self, address: real_connect(
        self, str(tmp_path / "X5") if address == "/tmp/.X11-unix/X5" else address))
    try:
        assert drive.x_display_problem(":5.0") is None
    finally:
        listening.close()


def test_drive_viewer_mirrors_the_simulation():
    """The GUI viewer's scene and mirroring, run on a DIRECT client (no display here)."""
    import pybullet as p

    from testbed.commands.drive import _Viewer
    from testbed.sim import Simulation
    from testbed.world import load_world

    world = load_world("scenario1")
    sim = Simulation(world, lidar=None)
    viewer = _Viewer(world, sim, gui=False)
    try:
        sim.command(0.5, 0.3)
        for _ in range(20):
            sim.step()
        viewer.follow()
        viewer.show_goal(1)
        assert viewer.keys() == set()
        mirrored = p.getBasePositionAndOrientation(viewer.robot.body, physicsClientId=viewer.client)
        actual = p.getBasePositionAndOrientation(sim.robot.body, physicsClientId=sim.client)
        assert mirrored[0] == pytest.approx(actual[0], abs=1e-12) and mirrored[1] == pytest.approx(actual[1], abs=1e-12)
        assert abs(actual[0][1] - world.start.pose[1]) > 0.05  # it did move
    finally:
        viewer.close()
        sim.close()
    assert viewer.keys() is None


def test_drive_refuses_an_output_folder_it_cannot_write_before_the_drive(tmp_path, monkeypatch, capsys):
    import testbed.commands.drive as drive
    from testbed.cli import main

    monkeypatch.setattr(drive, "display_problem", lambda: None)
    monkeypatch.setattr(drive._Viewer, "__init__", lambda *a, **k: pytest.fail("the drive began"))
    blocked = tmp_path / "file"
    blocked.write_text("")
    with pytest.raises(SystemExit) as exit_:
        main(["drive", "--world", "scenario1", "--out", str(blocked / "bags"), "--no-scan"])
    assert exit_.value.code == 2
    assert capsys.readouterr().err.startswith(
        f"testbed: error: {blocked / 'bags'}: output folder cannot be made: {blocked} is a file")


def test_drive_stopped_by_ctrl_c_leaves_no_output_folder_behind(tmp_path, monkeypatch):
    import testbed.commands.drive as drive
    from testbed.cli import main

    def interrupted(self):
        raise KeyboardInterrupt

    monkeypatch.setattr(drive, "display_problem", lambda: None)
    monkeypatch.setattr(drive._Viewer, "keys", interrupted)
    real_init = drive._Viewer.__init__
    monkeypatch.setattr(drive._Viewer, "__init__", lambda self, world, sim: real_init(self, world, sim, gui=False))
    with pytest.raises(SystemExit) as exit_:
        main(["drive", "--world", "scenario1", "--out", str(tmp_path / "new" / "bags"), "--no-scan"])
    assert exit_.value.code != 0 and not (tmp_path / "new").exists()


def test_drive_records_a_keyboard_trial_that_replays(tmp_path, monkeypatch):
    """The drive loop end to end with scripted keys (up for 2 s, then up+left, then q) on a
    DIRECT viewer, unpaced."""
    import testbed.commands.drive as drive
    from bridges.bag import read_trial_bag
    from testbed.cli import main
    from testbed.driving import replay_trial
    from testbed.world import load_world

    polls = iter([{KEY_UP}] * 50 + [{KEY_UP, KEY_LEFT}] * 25 + [{ord("q")}])
    monkeypatch.setattr(drive, "display_problem", lambda: None)
    monkeypatch.setattr(drive._Viewer, "keys", lambda self: next(polls))
    real_init = drive._Viewer.__init__
    monkeypatch.setattr(drive._Viewer, "__init__", lambda self, world, sim: real_init(self, world, sim, gui=False))
    monkeypatch.setattr(drive.time, "sleep", lambda s: None)
    with pytest.raises(SystemExit) as exit_:
        main(["drive", "--world", "scenario1", "--out", str(tmp_path), "--no-scan"])
    assert exit_.value.code == 0
    (bag,) = tmp_path.iterdir()
    assert bag.name == "scenario1-keyboard-s0-000.bag"
    trial = read_trial_bag(bag)
    assert trial.operator == "keyboard" and trial.meta["end"] == "stopped" and len(trial.cmd) == 75
    assert trial.cmd[-1, 0] == 0.5 and trial.cmd[-1, 1] == 0.9
    assert trial.pose[-1, 1] - trial.pose[0, 1] > 1.0
    assert replay_trial(load_world("scenario1"), trial).identical


def test_drive_stopped_before_the_first_command_writes_no_bag(tmp_path, monkeypatch, capsys):
    """Such a bag cannot be re-driven: run and replay refused it, and run --bags the folder."""
    import testbed.commands.drive as drive
    from testbed.cli import main

    monkeypatch.setattr(drive, "display_problem", lambda: None)
    monkeypatch.setattr(drive._Viewer, "keys", lambda self: {ord("q")})
    real_init = drive._Viewer.__init__
    monkeypatch.setattr(drive._Viewer, "__init__", lambda self, world, sim: real_init(self, world, sim, gui=False))
    with pytest.raises(SystemExit) as exit_:
        main(["drive", "--world", "scenario1", "--out", str(tmp_path / "new"), "--no-scan"])
    assert exit_.value.code == 0 and not (tmp_path / "new").exists()
    assert capsys.readouterr().err == "testbed: stopped before the first command: no bag written\n"
