"""The benchmarks under tools/ still run to their figures, at toy sizes (no timing is checked here:
the figures themselves are recorded in docs/benchmarks.md). A benchmark nobody runs rots: one
stopped before its first ratio when model files began to need their goal positions."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import TOY_BAYES_TREES, TOY_BAYES_TRIALS

TOOLS = Path(__file__).resolve().parents[1] / "tools"

RUNS = [
    ("bench_boir.py", ["--updates", "200"], "features + BOIR.update uses"),
    ("bench_maps.py", ["--worlds", "scenario1"], "scenario4 route start->d"),
    ("bench_mloii.py", ["--trials", "4", "--rounds", "1"], "one MLOII update (features + forest)"),
    ("bench_mloii_bayes.py", ["--trials", str(TOY_BAYES_TRIALS), "--trees", str(TOY_BAYES_TREES), "--passes", "1",
                              "--rounds", "1"],
     "budget / mloii-bayes"),
    ("bench_record.py", ["--worlds", "scenario1", "--repeat", "1"], "(bit-identical)"),
    ("bench_runner.py", ["--skip-compare", "--repeat", "1", "--estimators", "boir,nearest", "--worlds", "scenario1"],
     "per-update latency"),
    ("bench_sim.py", ["--duration", "2", "--repeat", "1"], "one control tick without lidar"),
]


def test_every_benchmark_is_covered():
    assert sorted(script for script, _, _ in RUNS) == sorted(p.name for p in TOOLS.glob("bench_*.py"))


@pytest.mark.parametrize("script, args, last_figure", RUNS, ids=[r[0] for r in RUNS])
def test_benchmark_runs_to_its_figures(script, args, last_figure, tmp_path, request):
    """Each runs to its last figure, leaves nothing in the temporary folder, and says of no
    comparison it makes that the two sides differ (bench_record replays its bags)."""
    if script == "bench_mloii_bayes.py":
        request.getfixturevalue("toy_bayes_model")  # the model it asks for, trained once for the session
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    done = subprocess.run([sys.executable, str(TOOLS / script), *args], capture_output=True, text=True, timeout=300,
                          env={**os.environ, "TMPDIR": str(tmp)})
    assert done.returncode == 0, done.stderr[-2000:]
    assert last_figure in done.stdout and "DIFFERENT" not in done.stdout, done.stdout[-2000:]
    assert not list(tmp.iterdir())
