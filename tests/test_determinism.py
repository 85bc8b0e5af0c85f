"""Determinism: the same world, seed and commands give bit-identical poses in fresh processes."""

from __future__ import annotations

import subprocess
import sys

DRIVE = r"""
import math, sys
import numpy as np
from testbed.sim import Simulation, sample_start
from testbed.world import load_world

world = load_world("scenario2")
sim = Simulation(world, seed=11)
sim.reset(sample_start(world, np.random.default_rng(11)))
poses, scans = [], []
for k in range(400):
    if k % 5 == 0:
        sim.command(0.6 + 0.3 * math.sin(k / 40), 0.8 * math.sin(k / 25))
    sim.step()
    poses.append(sim.pose + sim.velocity)
    if sim.scan_due():
        scans.append(sim.scan())
sim.close()
sys.stdout.buffer.write(np.array(poses).tobytes() + np.array(scans).tobytes())
"""


def run_fresh() -> bytes:
    done = subprocess.run([sys.executable, "-c", DRIVE], capture_output=True, check=True, timeout=120)
    return done.stdout


def test_two_fresh_processes_give_identical_bytes():
    first, second = run_fresh(), run_fresh()
    assert len(first) == 400 * 6 * 8 + 80 * 720 * 8
    assert first == second
