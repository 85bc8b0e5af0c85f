"""BOIR: the recursive Bayesian filter over per-goal path length and angle, with its action model.

State: the intended goal among n goals, uniform prior. Each update predicts with the transition
T[i][i] = 1 - D, T[i][j] = D / (n - 1), then weighs the prediction with the likelihood

    L_g = exp(-(A_g / max_angle) / w_angle) * exp(-(P_g / max_path) / w_path)

(A_g the unsigned angle to goal g in degrees, P_g its path length in metres) and normalises.

AIRM, the optional action model: an explicit indication (an `Indication` event in the step)
whose nearest goal lies within `airm_radius` sets the belief to `airm_belief` for that goal
(the rest share what is left) and that update returns it. For the next `airm_steps` updates,
k = 1 .. airm_steps, the posterior is further multiplied by a term giving that goal
d_k = airm_start - (airm_start - airm_end) * k / airm_steps and every other goal
(1 - d_k) / (n - 1). An indication farther than `airm_radius` from every goal is ignored;
of several in one step, the latest that is not counts.

The defaults are those of BOIR's published scenario scripts (github.com/uob-erl/
operator_intent_packages, bayes_scenarios/Scenario{1,2,3,4}_BAYES.py: maxA 180, maxP 25,
w_phi 0.6, w_path 0.4, Delta 0.2 in all four; AIRM, in the scenario3 and scenario4 scripts:
P0 0.95 for a point within 4 m, then a term falling linearly from 0.95 towards 0.35 over 10
loops). Those scripts loop at a nominal 4 Hz (`rospy.Rate(4)`; the AIRM loop is not
rate-limited, each pass as long as its planner calls); here an update comes at the runner's
`--rate`, 10 Hz by default, so the switching probability acts 2.5 times as often per second
(`--rate 4` runs the estimators at 4 Hz). Their AIRM also weighs the indication's own loop
with the likelihood and starts the term at k = 0, so it ends at 0.41; this one follows the
testbed's contract above (k = 1 .. airm_steps, ending at airm_end).
"""

from __future__ import annotations

import math
from typing import Mapping, Sequence

import numpy as np

from testbed.estimator import Context, Estimator, check_flag, check_number
from testbed.features import Indication, Step
from testbed.features import goal_positions
from testbed.hookspecs import RegisterEstimator, hookimpl
from testbed.intent_filter import update as filter_update


def step_goal_positions(step: Step, context_positions: Mapping[str, tuple[float, float]] | None) -> np.ndarray:
    """(n, 2) goal positions: from the context, else from the robot pose, distance and bearing."""
    if context_positions is not None:
        return np.array([context_positions[g] for g in step.goals], dtype=float)
    if step.pose is None:
        raise ValueError("an indication is a point in the world, and nothing places the goals there: score the "
                         "feature log with --world, or give it pose columns (x, y, yaw)")
    return goal_positions(step.pose, step.distance, step.bearing)


class BOIR(Estimator):
    """Bayesian filter over path length and angle per goal (BOIR), with optional AIRM."""

    uses_scan = False

    def __init__(
        self,
        switch_prob: float = 0.2,
        max_angle: float = 180.0,
        w_angle: float = 0.6,
        max_path: float = 25.0,
        w_path: float = 0.4,
        airm: bool = True,
        airm_radius: float = 4.0,
        airm_belief: float = 0.95,
        airm_start: float = 0.95,
        airm_end: float = 0.35,
        airm_steps: int = 10,
    ):
        self.switch_prob = switch_prob
        self.max_angle = max_angle
        self.w_angle = w_angle
        self.max_path = max_path
        self.w_path = w_path
        self.airm = airm
        self.airm_radius = airm_radius
        self.airm_belief = airm_belief
        self.airm_start = airm_start
        self.airm_end = airm_end
        self.airm_steps = airm_steps

    def check_params(self) -> None:
        check_number("switch_prob", self.switch_prob, 0.0, 1.0)
        for name in ("max_angle", "w_angle", "max_path", "w_path"):
            check_number(name, getattr(self, name), 0.0, above=True)
        check_flag("airm", self.airm)
        check_number("airm_radius", self.airm_radius, 0.0)
        for name in ("airm_belief", "airm_start", "airm_end"):
            check_number(name, getattr(self, name), 0.0, 1.0)
        check_number("airm_steps", self.airm_steps, 1, integer=True)

    def reset(self, goals: Sequence[str], context: Context) -> None:
        n = len(goals)
        self.belief_ = np.full(n, 1.0 / n)
        self.positions_ = context.positions
        self.angle_weight_ = -math.degrees(1.0) / (self.max_angle * self.w_angle)
        self.path_weight_ = -1.0 / (self.max_path * self.w_path)
        self.airm_goal_: int | None = None
        self.airm_k_ = 0

    def _indicated_goal(self, step: Step, event: Indication) -> int | None:
        positions = step_goal_positions(step, self.positions_)
        gaps = np.hypot(positions[:, 0] - event.x, positions[:, 1] - event.y)
        nearest = int(np.argmin(gaps))
        return nearest if gaps[nearest] <= self.airm_radius else None

    def _spread(self, goal: int, share: float, n: int) -> np.ndarray:
        term = np.full(n, (1.0 - share) / (n - 1)) if n > 1 else np.ones(1)
        term[goal] = share if n > 1 else 1.0
        return term

    def update(self, step: Step) -> np.ndarray:
        n = self.belief_.shape[0]
        if self.airm and step.events:
            # the latest indication near a goal: one far from every goal, ignored, hides none before it
            goal = next(filter(lambda g: g is not None, (self._indicated_goal(step, e) for e in reversed(step.events))),
                        None)
            if goal is not None:
                self.airm_goal_, self.airm_k_ = goal, 0
                self.belief_ = self._spread(goal, self.airm_belief, n)
                return self.belief_.copy()
        # log L_g = -(A_g in degrees / max_angle) / w_angle - (P_g / max_path) / w_path
        log_l = step.angle * self.angle_weight_ + step.path_length * self.path_weight_
        belief = filter_update(self.belief_, log_l, self.switch_prob)
        if self.airm_goal_ is not None:
            self.airm_k_ += 1
            d_k = self.airm_start - (self.airm_start - self.airm_end) * self.airm_k_ / self.airm_steps
            belief = belief * self._spread(self.airm_goal_, d_k, n)
            belief /= belief.sum()
            if self.airm_k_ >= self.airm_steps:
                self.airm_goal_ = None
        self.belief_ = belief
        return belief.copy()


@hookimpl
def register_estimators(register: RegisterEstimator) -> None:
    register("boir", BOIR)
