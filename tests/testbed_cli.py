"""Run the `testbed` command in a subprocess, as a user would (exit codes, stderr, no traceback)."""

from __future__ import annotations

import subprocess
import sys


def run_testbed(*args: str, **kw) -> subprocess.CompletedProcess:
    """`python -m testbed ARGS`, output captured as text; `kw` goes to subprocess.run."""
    return subprocess.run([sys.executable, "-m", "testbed", *args], capture_output=True, text=True, **kw)
