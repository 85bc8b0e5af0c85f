"""Output files: written all together or not at all, Ctrl-C held off where it would split them."""

import errno
import signal
import subprocess
import sys

import pytest

from testbed.errors import InputError
from testbed.files import atomic_path, interrupts_deferred, output_file, staged_output


def _contents(folder):
    return {p.name: p.read_text() for p in folder.iterdir()}


def test_staged_output_replaces_the_set_together(tmp_path):
    (tmp_path / "a.txt").write_text("old a")
    (tmp_path / "keep.txt").write_text("kept")
    with staged_output(tmp_path) as stage:
        (stage / "a.txt").write_text("new a")
        (stage / "b.txt").write_text("new b")
        assert {p.name for p in tmp_path.iterdir()} == {"a.txt", "keep.txt", stage.name}
    assert _contents(tmp_path) == {"a.txt": "new a", "b.txt": "new b", "keep.txt": "kept"}


@pytest.mark.parametrize("stop", [RuntimeError("plot failed"), KeyboardInterrupt()])
def test_a_failed_or_interrupted_write_leaves_the_folder_as_it_was(tmp_path, stop):
    (tmp_path / "a.txt").write_text("old a")
    with pytest.raises(type(stop)):
        with staged_output(tmp_path) as stage:
            (stage / "a.txt").write_text("new a")
            raise stop
    assert _contents(tmp_path) == {"a.txt": "old a"}


def test_a_signal_as_the_stage_is_made_leaves_no_stage(tmp_path, monkeypatch):
    """SIGHUP as the staging folder appeared (which the SIGHUP test waits for) could land before
    its cleanup took charge of it, and the folder stayed in --out for good: the signal is held
    off until then, and delivered inside the block."""
    import signal
    from pathlib import Path

    real_touch = Path.touch

    def touch_and_hang_up(self, *args, **kwargs):
        real_touch(self, *args, **kwargs)
        if self.parent.name.startswith(".testbed-staging-"):
            signal.raise_signal(signal.SIGINT)

    monkeypatch.setattr(Path, "touch", touch_and_hang_up)
    with pytest.raises(KeyboardInterrupt):
        with staged_output(tmp_path):
            pytest.fail("the block ran: the signal came after the stage was handed over")
    assert list(tmp_path.iterdir()) == []


def test_a_stage_that_cannot_be_made_is_the_error(tmp_path, monkeypatch):
    """A full disk can fail the stage's mkdtemp: that OSError, naming it, is the error (it
    became a TypeError on the stage not yet made, with a traceback)."""
    import errno
    import tempfile

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device", str(tmp_path / ".testbed-staging-x"))

    monkeypatch.setattr(tempfile, "mkdtemp", full)
    with pytest.raises(OSError) as err:
        with staged_output(tmp_path):
            pytest.fail("the block ran without a stage")
    assert err.value.errno == errno.ENOSPC and err.value.filename == str(tmp_path / ".testbed-staging-x")
    assert list(tmp_path.iterdir()) == []


def test_a_folder_in_the_way_is_refused_before_anything_is_replaced(tmp_path):
    (tmp_path / "a.txt").write_text("old a")
    (tmp_path / "b.txt").mkdir()
    with pytest.raises(InputError, match=r"b\.txt: a folder is in the way of this output file; nothing was written"):
        with staged_output(tmp_path) as stage:
            (stage / "a.txt").write_text("new a")
            (stage / "b.txt").write_text("new b")
    assert (tmp_path / "a.txt").read_text() == "old a" and sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "b.txt"]


def test_a_failed_write_names_the_output_file_not_the_staging_one(tmp_path):
    """A full disk fails on the staged file (hidden, gone afterwards): the error names the file
    the user asked for."""
    (tmp_path / "a.txt").write_text("old a")
    with pytest.raises(OSError) as err:
        with staged_output(tmp_path) as stage:
            (stage / "plots").mkdir()
            raise OSError(errno.ENOSPC, "No space left on device", str(stage / "plots" / "accuracy.png"))
    assert err.value.filename == str(tmp_path / "plots" / "accuracy.png") and err.value.errno == errno.ENOSPC
    assert _contents(tmp_path) == {"a.txt": "old a"}


def test_ctrl_c_is_delivered_after_the_deferred_block():
    done = []
    with pytest.raises(KeyboardInterrupt):
        with interrupts_deferred():
            signal.raise_signal(signal.SIGINT)
            done.append("finished")
    assert done == ["finished"] and signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_sigterm_is_delivered_after_the_deferred_block():
    class Terminated(Exception):
        pass

    def terminate(signum, frame):
        raise Terminated

    done = []
    previous = signal.signal(signal.SIGTERM, terminate)
    try:
        with pytest.raises(Terminated):
            with interrupts_deferred():
                signal.raise_signal(signal.SIGTERM)
                done.append("finished")
        assert done == ["finished"] and signal.getsignal(signal.SIGTERM) is terminate
    finally:
        signal.signal(signal.SIGTERM, previous)


def test_a_failed_write_names_the_file_and_leaves_nothing(tmp_path):
    target = tmp_path / "model.npz"
    with pytest.raises(OSError) as failed:
        with atomic_path(target) as tmp:
            tmp.write_bytes(b"partial")
            raise OSError(28, "No space left on device")  # as a write into an open file raises it
    assert failed.value.filename == str(target) and failed.value.strerror == "No space left on device"
    assert list(tmp_path.iterdir()) == []


def test_output_file_is_checked_before_any_work(tmp_path):
    assert output_file(tmp_path / "new" / "m.npz") == tmp_path / "new" / "m.npz"
    with pytest.raises(InputError, match="is a folder; expected a file name"):
        output_file(tmp_path)


def test_a_pipe_or_device_is_refused_not_replaced(tmp_path):
    """A rename over a FIFO (or /dev/null, when run as root) would replace it with a file."""
    import os
    import stat

    from testbed_cli import run_testbed

    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    for check in (output_file, lambda p: atomic_path(p).__enter__()):
        with pytest.raises(InputError, match="fifo: is a device, pipe or socket, not a file; expected a file name"):
            check(fifo)
    refused = run_testbed("train", "--world", "scenario1", "--trials", "4", "--out", str(fifo), "--quiet",
                          timeout=120)
    assert refused.returncode == 2 and refused.stderr.strip().splitlines() == [
        f"testbed: error: {fifo}: is a device, pipe or socket, not a file; expected a file name"]
    assert stat.S_ISFIFO(os.stat(fifo).st_mode) and sorted(p.name for p in tmp_path.iterdir()) == ["fifo"]
    with pytest.raises(InputError, match="fifo: is a device, pipe or socket"):
        with staged_output(tmp_path) as stage:
            (stage / "fifo").write_text("results")
    assert stat.S_ISFIFO(os.stat(fifo).st_mode) and sorted(p.name for p in tmp_path.iterdir()) == ["fifo"]


def _refused_as_input(r, path):
    assert r.returncode == 2 and r.stderr == (f"testbed: error: {path}: is an input of this command too; writing it "
                                              "would destroy that input (give another output path)\n"), r.stderr


def test_no_command_writes_over_a_file_it_reads(tmp_path):
    """train --out, score --model and show --out naming the command's own input replaced the
    world file or the feature log with a model or a picture."""
    import shutil
    from pathlib import Path

    from testbed_cli import run_testbed

    root = Path(__file__).resolve().parent.parent
    world = shutil.copy(root / "worlds/scenario1.yaml", tmp_path / "mine.yaml")
    log = shutil.copy(root / "docs/examples/scenario1-example.csv", tmp_path / "log.csv")
    picture = shutil.copy(world, tmp_path / "world.png")  # a world file, whatever its name
    before = {p: Path(p).read_bytes() for p in (world, log, picture)}
    _refused_as_input(run_testbed("train", "--world", world, "--trials", "4", "--out", world, "--quiet"), world)
    _refused_as_input(run_testbed("score", "--features", log, "-e", "mloii", "--world", "scenario1", "--model", log,
                                  "--retrain"), log)
    _refused_as_input(run_testbed("run", "--world", world, "-e", "mloii", "--model", world, "--retrain",
                                  "--operators", "p1", "--trials-per-operator", "1", "--quiet"), world)
    _refused_as_input(run_testbed("show", "--world", picture, "--out", picture), picture)
    assert {p: Path(p).read_bytes() for p in before} == before



def test_an_out_folder_file_that_is_an_input_is_refused_and_nothing_is_written(tmp_path):
    """A world or a bag named like one of run's or compare's outputs in their --out folder was
    replaced by the results."""
    import shutil
    from pathlib import Path

    from testbed_cli import run_testbed

    root = Path(__file__).resolve().parent.parent
    short = ("-e", "nearest", "--operators", "p1", "--trials-per-operator", "1", "--quiet")
    for command, output in (("run", "results.json"), ("compare", "compare.md")):
        out = tmp_path / command
        out.mkdir()
        world = out / output
        shutil.copy(root / "worlds/scenario1.yaml", world)  # YAML, whatever its name
        before = world.read_bytes()
        _refused_as_input(run_testbed(command, "--world", world, *short, "--out", out), world)
        assert world.read_bytes() == before and sorted(p.name for p in out.iterdir()) == [output]
    # a --model file read (not trained into, which --retrain does) is an input too, refused
    # before it is read, so that it need not be a model
    model = tmp_path / "run" / "results.json"
    model.write_bytes(b"not read")
    before = model.read_bytes()
    _refused_as_input(run_testbed("run", "--world", "scenario1", *short, "-e", "mloii", "--model", model, "--out",
                                  model.parent), model)
    assert model.read_bytes() == before
    compared = tmp_path / "compare" / "compare.json"  # compare noted it only after the trials
    compared.write_bytes(b"not read")
    _refused_as_input(run_testbed("compare", "--world", "scenario1", *short, "-e", "mloii", "--model", compared,
                                  "--out", compared.parent), compared)
    assert compared.read_bytes() == b"not read"


@pytest.mark.parametrize("command, output", [("run", "results.json"), ("compare", "compare.json")])
def test_a_model_trained_into_one_of_the_out_files_is_refused_before_the_work(tmp_path, command, output):
    """The results replaced the model just trained, silently."""
    from testbed_cli import run_testbed

    model = tmp_path / output
    r = run_testbed(command, "--world", "scenario1", "-e", "mloii", "--param", "mloii.trials=4", "--retrain",
                    "--model", model, "--out", tmp_path, "--operators", "p1", "--trials-per-operator", "1", "--quiet")
    assert r.returncode == 2 and r.stderr == (f"testbed: error: --model: {model} is also one of --out's files: the "
                                              "results would replace the model trained into it\n")
    assert list(tmp_path.iterdir()) == []


def test_an_output_folder_blocked_by_a_file_or_a_dangling_link_says_which(tmp_path):
    """mkdir's own word was "File exists"; show found it only after drawing."""
    from testbed_cli import run_testbed

    (tmp_path / "afile").write_text("")
    (tmp_path / "dangling").symlink_to(tmp_path / "nowhere")
    shown = run_testbed("show", "--world", "scenario1", "--out", "afile/x.png", cwd=tmp_path)
    assert shown.returncode == 2 and shown.stderr == (
        "testbed: error: afile: output folder cannot be made: it is a file\n"), shown.stderr
    ran = run_testbed("run", "--world", "scenario1", "-e", "nearest", "--out", "dangling/sub", cwd=tmp_path)
    assert ran.returncode == 2 and ran.stderr == (
        "testbed: error: dangling/sub: output folder cannot be made: dangling is a link to nothing\n"), ran.stderr

@pytest.mark.parametrize("command", [("show", "--world", "/dev/zero", "--out", "x.png"),
                                     ("score", "--features", "/dev/zero", "-e", "boir")])
def test_an_endless_input_is_refused_not_read_for_ever(tmp_path, command):
    from testbed_cli import run_testbed

    r = run_testbed(*command, cwd=tmp_path, timeout=60)
    what, limit = ("world file", 16) if command[0] == "show" else ("feature log", 1024)
    assert r.returncode == 2 and r.stderr == f"testbed: error: /dev/zero: larger than {limit} MiB, no {what}\n"


@pytest.mark.parametrize("command", ["run", "compare"])
def test_an_out_folder_whose_writing_fails_is_removed_again(tmp_path, command):
    """A full disk (here a file size limit) when the results are written left the folders the
    command had made, empty; a failure during the trials already removed them."""
    import resource
    import subprocess
    import sys

    from testbed.robot import husky_urdf

    husky_urdf()  # into the session's cache: with the limit the simulation could not write it (run alone)

    def small_files() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (4096, 4096))  # Python ignores SIGXFSZ: writes fail, EFBIG

    done = subprocess.run([sys.executable, "-m", "testbed", command, "--world", "scenario1", "-e", "nearest",
                           "--operators", "p1", "--trials-per-operator", "1", "--quiet", "--out", "new/sub"],
                          capture_output=True, text=True, cwd=tmp_path, preexec_fn=small_files, timeout=120)
    last = done.stderr.splitlines()[-1]  # (matplotlib may say first that it cannot save its font cache)
    assert done.returncode == 2 and last.startswith("testbed: error: new/sub/") and last.endswith(": File too large")
    assert not (tmp_path / "new").exists()


def test_show_leaves_no_folder_it_made_when_the_picture_cannot_be_written(tmp_path):
    """show makes --out's folder before drawing, to refuse a bad path at once; a failure (here a
    file size limit) or Ctrl-C while drawing left it behind, empty."""
    import resource
    import subprocess
    import sys

    def small_files() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (4096, 4096))

    done = subprocess.run([sys.executable, "-m", "testbed", "show", "--world", "scenario1", "--out", "new/sub/x.png"],
                          capture_output=True, text=True, cwd=tmp_path, preexec_fn=small_files, timeout=120)
    last = done.stderr.splitlines()[-1]
    assert done.returncode == 2 and last == "testbed: error: --out: cannot write new/sub/x.png (File too large)", last
    assert not (tmp_path / "new").exists()


def test_an_error_opening_the_temporary_names_the_output_file(tmp_path):
    """A folder made read-only while a model trained said '.m.npz.2198.58cd1a25.tmp: Permission
    denied', a name the user never gave."""
    target = tmp_path / "m.npz"
    with pytest.raises(OSError) as failed:
        with atomic_path(target) as tmp:
            raise PermissionError(errno.EACCES, "Permission denied", str(tmp))
    assert failed.value.filename == str(target) and failed.value.errno == errno.EACCES


def test_an_output_folder_removed_while_the_results_are_written_is_an_error_not_a_success(tmp_path):
    """Its writes made the folder again (atomic_path makes folders), and the command said it
    wrote 11 files, exit 0, with six of them there."""
    import shutil

    from testbed.files import write_atomic

    out = tmp_path / "out"
    with pytest.raises(OSError) as failed:
        with staged_output(out) as stage:
            write_atomic(stage / "results.json", "{}")
            shutil.rmtree(out)
            write_atomic(stage / "accuracy.png", b"png")
    assert failed.value.errno == errno.ENOENT and failed.value.filename == str(out)
    assert "removed or replaced while the results were written" in failed.value.strerror
    assert not list(out.iterdir())


def test_folders_a_failed_command_made_go_deepest_first_across_its_folders(tmp_path):
    """--out nf/out --save-bags nf/bags: nf, listed before nf/bags, was still in use when its
    turn came, and stayed behind empty."""
    from testbed.files import output_folders

    with pytest.raises(KeyboardInterrupt):
        with output_folders(tmp_path / "nf" / "out", tmp_path / "nf" / "bags"):
            raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []


def test_an_import_interrupted_by_ctrl_c_is_an_interruption_not_a_traceback(monkeypatch, capsys):
    """A compiled extension interrupted while it initialises raises ImportError from the
    KeyboardInterrupt: 48 lines of traceback and exit 1."""
    import testbed.cli

    def interrupted_import(**kwargs):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as exc:
            raise ImportError("initialization failed") from exc

    monkeypatch.setattr(testbed.cli.cli, "main", interrupted_import)
    with pytest.raises(SystemExit) as stopped:
        testbed.cli.main(["worlds"])
    assert stopped.value.code == 130 and capsys.readouterr().err == "testbed: interrupted\n"


def test_signals_during_the_shutdown_are_ignored():
    """SIGTERM while loky's workers were joined after the table printed a 14-line traceback,
    exit 0 (only Ctrl-C was ignored once the command was done)."""
    import subprocess
    import sys

    script = ("import signal, sys\n"
              "sys.argv = ['testbed', 'worlds']\n"
              "from testbed.cli import main\n"
              "try:\n    main()\nexcept SystemExit:\n    pass\n"
              "print([signal.getsignal(s) is signal.SIG_IGN for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)])\n")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines()[-1] == "[True, True, True]"


@pytest.mark.parametrize("args", [("worlds", "--json"), ("estimators",),
                                  ("record", "--world", "scenario1", "--trials", "1", "--no-scan", "--quiet", "--out")])
def test_output_to_a_full_disk_is_one_line_naming_standard_output(args, tmp_path):
    """A write to standard output names no file: it was a 24-line traceback and exit 1 (record's
    line went through tqdm.write, after the bag was written whole)."""
    args = (*args, str(tmp_path / "bags")) if args[-1] == "--out" else args
    with open("/dev/full", "w") as full:
        done = subprocess.run([sys.executable, "-m", "testbed", *args], stdout=full, stderr=subprocess.PIPE,
                              text=True, timeout=60)
    assert (done.returncode, done.stderr) == (2, "testbed: error: standard output: No space left on device\n")
    if args[0] == "record":
        assert [p.name for p in (tmp_path / "bags").iterdir()] == ["scenario1-p1-s0-000.bag"]


def test_output_options_ask_for_write_permission_only():
    """A write-only drop folder (mode 333) or file was refused as "not readable" by click.Path's
    default check (seen as a non-root user; root passes every access check, so this reads the
    options' types, which the CLI applies as they are)."""
    from testbed.cli import cli
    from testbed.commands.paths import PathOption

    outputs = {(name, p.name) for name, command in cli.commands.items() for p in command.params
               if isinstance(p.type, PathOption) and p.name in ("out", "out_dir", "save_bags")}
    assert len(outputs) == 7, outputs
    for name, option in outputs:
        param = next(p for p in cli.commands[name].params if p.name == option)
        assert isinstance(param.type, PathOption) and param.type.readable is False, (name, option)


def test_main_called_from_python_leaves_the_process_as_it_was(monkeypatch, capsys):
    """main(argv) installed its SIGTERM/SIGHUP handlers and variables for good: a SIGTERM to the
    caller (a test session) later became a Terminated in whatever it was doing."""
    import os

    from testbed.cli import main

    monkeypatch.delenv("PYTHONFAULTHANDLER", raising=False)
    monkeypatch.setenv("PYTHONWARNINGS", "default")
    before = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGHUP)}
    with pytest.raises(SystemExit) as done:
        main(["worlds"])
    assert done.value.code == 0 and "scenario1" in capsys.readouterr().out
    assert {s: signal.getsignal(s) for s in before} == before
    assert os.environ["PYTHONWARNINGS"] == "default" and "PYTHONFAULTHANDLER" not in os.environ
