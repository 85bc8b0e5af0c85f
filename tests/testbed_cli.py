"""Run the `testbed` command in a subprocess, as a user would (exit codes, stderr, no traceback)."""

from __future__ import annotations

import signal
import subprocess
import sys


TESTBED = [sys.executable, "-m", "testbed"]


def run_testbed(*args: object, **kw) -> subprocess.CompletedProcess:
    """`python -m testbed ARGS` (each as str), output captured as text; `kw` goes to
    subprocess.run, with a timeout of 10 minutes unless it gives one."""
    kw.setdefault("timeout", 600)
    return subprocess.run([*TESTBED, *map(str, args)], capture_output=True, text=True, **kw)


def default_sigint() -> None:
    """`preexec_fn` for a child the tests stop with SIGINT: give it SIGINT's default action, as a
    terminal's foreground job has. A suite started in the background of a non-interactive shell
    inherits SIGINT ignored, and Python (rosmaster, testbed) keeps it so."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
