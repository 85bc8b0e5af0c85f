"""Output files: written all together or not at all, Ctrl-C held off where it would split them."""

import signal

import pytest

from testbed.errors import InputError
from testbed.files import output_file, sigint_deferred, staged_output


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


def test_a_folder_in_the_way_is_refused_before_anything_is_replaced(tmp_path):
    (tmp_path / "a.txt").write_text("old a")
    (tmp_path / "b.txt").mkdir()
    with pytest.raises(InputError, match=r"b\.txt: a folder is in the way of this output file; nothing was written"):
        with staged_output(tmp_path) as stage:
            (stage / "a.txt").write_text("new a")
            (stage / "b.txt").write_text("new b")
    assert (tmp_path / "a.txt").read_text() == "old a" and sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "b.txt"]


def test_ctrl_c_is_delivered_after_the_deferred_block():
    done = []
    with pytest.raises(KeyboardInterrupt):
        with sigint_deferred():
            signal.raise_signal(signal.SIGINT)
            done.append("finished")
    assert done == ["finished"] and signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_output_file_is_checked_before_any_work(tmp_path):
    assert output_file(tmp_path / "new" / "m.npz") == tmp_path / "new" / "m.npz"
    with pytest.raises(InputError, match="is a folder; expected a file name"):
        output_file(tmp_path)
