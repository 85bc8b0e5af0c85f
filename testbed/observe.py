"""From a trial to the observation stream every estimator sees: steps at the update rate."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from testbed.errors import InputError
from testbed.protocol import DEFAULT_RATE
from testbed.features import STEP_FEATURES, FeatureStage, Indication, Step

if TYPE_CHECKING:
    from testbed.maps import WorldMaps
    from testbed.trial import Trial


@dataclass(frozen=True)
class Observations:
    """The steps of one trial at the estimator rate, with the true goal index of each (-1: unknown)."""

    steps: list[Step]
    labels: np.ndarray

    @property
    def t(self) -> np.ndarray:
        """The steps' times (s)."""
        return np.array([s.t for s in self.steps])

    def digest(self) -> str:
        """A hash of everything the estimators are shown, to prove streams are identical."""
        return stream_digest(self.steps)


def update_indices(t: np.ndarray, rate: float) -> np.ndarray:
    """Indices of the samples at which estimators update: the latest sample at or before each
    multiple of 1/rate from the first sample on."""
    if not 1e-9 <= rate <= 1e9:  # a period of at least the grid's 1 ns, and one that fits its int64
        raise InputError(f"rate: expected a rate from 1e-9 to 1e9 Hz, got {rate}")
    if t.size == 0:
        return np.zeros(0, dtype=int)
    # Integer nanoseconds keep the grid exact, whatever the sample rate of the source. A sample
    # is taken when a grid time falls at or after it and before the next sample (for the last,
    # at or before its own time): the grid itself is never built, so any rate costs O(samples).
    ns = np.round((t - t[0]) * 1e9).astype(np.int64)
    period = int(round(1e9 / rate))
    first_tick = -(-ns // period) * period  # the first grid time at or after each sample
    return np.flatnonzero(first_tick < np.append(ns[1:], ns[-1] + 1))


def observe(trial: Trial, maps: WorldMaps | None, rate: float = DEFAULT_RATE) -> Observations:
    """Run the shared feature stage over a trial at `rate` Hz."""
    stage = FeatureStage(trial.goals, maps)
    idx = update_indices(trial.t, rate)
    scans = trial.scans if trial.scans is not None and len(trial.scans) > 0 else None
    if scans is not None:  # a read-only view: every estimator gets the same scan, none may change it
        scans = scans.view()
        scans.flags.writeable = False
    events = sorted(trial.events, key=lambda e: e[0])
    steps: list[Step] = []
    cursor = 0
    for i in idx:
        t = float(trial.t[i])
        scan = None
        if scans is not None:
            assert trial.scan_t is not None  # a trial's scans come with their times
            k = int(np.searchsorted(trial.scan_t, t, side="right")) - 1
            scan = scans[k] if k >= 0 else None
        fired: list[Indication] = []  # the events since the last step, each given once
        while cursor < len(events) and events[cursor][0] <= t:
            fired.append(Indication(float(events[cursor][1]), float(events[cursor][2])))
            cursor += 1
        steps.append(stage.step(t, trial.pose[i], trial.velocity[i], scan=scan, events=tuple(fired)))
    labels = np.asarray(trial.true_goal, dtype=int)[idx]
    return Observations(steps, labels)


def stream_digest(steps: list[Step]) -> str:
    """SHA-256 over everything a step shows, every step in order: the time, the per-goal
    features, the pose, the velocity, the scan and the events."""
    h = hashlib.sha256()
    for s in steps:
        h.update(np.float64(s.t).tobytes())
        for name in STEP_FEATURES:
            h.update(np.ascontiguousarray(getattr(s, name), dtype=np.float64).tobytes())
        for part in (s.pose, s.velocity, s.scan):  # a marker byte keeps absent parts apart
            h.update(b"\0" if part is None else b"\1" + np.ascontiguousarray(part, dtype=np.float64).tobytes())
        for e in s.events:
            h.update(np.array([e.x, e.y], dtype=np.float64).tobytes())
    return h.hexdigest()
