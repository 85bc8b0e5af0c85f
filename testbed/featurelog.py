"""Feature logs: CSV files of per-goal features, one row per update step (docs/feature-logs.md).

Columns: `t` (s, increasing), `label` (the true goal's name; empty where it is unknown: the
row is fed to the estimators but not scored), for each goal G `G.distance`, `G.bearing`,
`G.angle`, `G.approach_speed`, `G.path_length`; optional `x`, `y`, `yaw` (together), `vx`, `vy`
(together), `omega` (with vx, vy) and `indication_x`, `indication_y` (together; both empty on
rows without an explicit indication). Goal names and their order come from the header.
Reading is strict: any problem is an InputError naming file, row (a line of the file; the header
is the first non-blank line) and column. A log needs at least one labelled row.
"""

from __future__ import annotations

import codecs
import csv
import io
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np

from testbed.files import atomic_path, read_input
from testbed.errors import InputError
from testbed.features import MAX_TIME, STEP_FEATURES, Indication, Step, goal_positions
from testbed.trial import UNKNOWN_GOAL
from testbed.values import MAX_MAGNITUDE

# The values each feature can take (metres, radians) and how the error says it; a value outside
# is a unit or sign mistake. SLACK lets a log written with few digits (pi as 3.142) through.
RANGES = {"distance": (0.0, math.inf, ">= 0 m"), "bearing": (-math.pi, math.pi, "in [-pi, pi] rad"),
          "angle": (0.0, math.pi, "in [0, pi] rad"), "path_length": (0.0, math.inf, ">= 0 m")}
SLACK = 1e-3
MAX_LOG_BYTES = 1 << 30  # 1 GiB: days of steps at 10 Hz (a /dev/zero would fill the memory)
# What a CSV number looks like: float() would also take "1_000" and digits of other scripts.
NUMBER = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)(e[+-]?\d+)?|[+-]?(inf|infinity|nan)", re.IGNORECASE | re.ASCII)
POSE = ("x", "y", "yaw")
VELOCITY = ("vx", "vy")
OMEGA = "omega"
INDICATION = ("indication_x", "indication_y")
PLAIN = ("t", "label", *POSE, *VELOCITY, OMEGA, *INDICATION)


@dataclass(frozen=True)
class FeatureLog:
    """A validated feature log; per-goal arrays are (N, n_goals) in goal order."""

    path: str
    goals: tuple[str, ...]
    t: np.ndarray
    labels: np.ndarray
    features: dict[str, np.ndarray]
    pose: np.ndarray | None
    velocity: np.ndarray | None
    events: tuple[tuple[Indication, ...], ...]

    def iter_steps(self) -> Iterator[Step]:
        """The rows as feature steps, in order."""
        f = self.features
        for i in range(len(self.t)):
            yield Step(
                float(self.t[i]), self.goals, f["distance"][i], f["bearing"][i], f["angle"][i],
                f["approach_speed"][i], f["path_length"][i],
                None if self.pose is None else _triple(self.pose[i]),
                None if self.velocity is None else _triple(self.velocity[i]),
                None, self.events[i],
            )

    def positions(self) -> dict[str, tuple[float, float]] | None:
        """Goal positions implied by the first row's pose, distance and bearing (None without pose)."""
        if self.pose is None:
            return None
        xy = goal_positions(self.pose[0], self.features["distance"][0], self.features["bearing"][0])
        return {g: (float(gx), float(gy)) for g, (gx, gy) in zip(self.goals, xy)}


def _header(path: str, row: int, header: list[str]) -> tuple[tuple[str, ...], dict[str, int]]:
    where = f"{path}: row {row}"
    index: dict[str, int] = {}
    goals: list[str] = []
    for i, name in enumerate(header):
        if name in index:
            raise InputError(f"{where}: column {name!r}: duplicate column")
        index[name] = i
        if name in PLAIN:
            continue
        goal, dot, feature = name.rpartition(".")
        if not dot or not goal or feature not in STEP_FEATURES:
            raise InputError(f"{where}: column {name!r}: unknown column (expected t, label, "
                             f"GOAL.{{{','.join(STEP_FEATURES)}}} or {', '.join(PLAIN[2:])})")
        if goal != goal.strip():  # labels are read stripped: 'a' would be no goal of 'a '
            raise InputError(f"{where}: column {name!r}: goal name {goal!r} has spaces at its ends")
        if goal not in goals:
            goals.append(goal)
    required = ["t", "label"] + [f"{g}.{f}" for g in goals for f in STEP_FEATURES]
    groups = [POSE, VELOCITY, INDICATION] + ([(OMEGA, *VELOCITY)] if OMEGA in index else [])
    for group in groups:
        if any(c in index for c in group):
            required += group
    for name in required:
        if name not in index:
            raise InputError(f"{where}: column {name!r}: missing column")
    if len(goals) < 2:  # as in a world: with one goal there is no intent to recognise
        got = f"only {goals[0]}'s" if goals else "none"
        raise InputError(f"{where}: expected the columns of at least 2 goals (GOAL.distance, ...), got {got}")
    return tuple(goals), index


def _number(path: str, row: int, column: str, text: str, allow_inf: bool = False, limit: float = MAX_MAGNITUDE,
            what: str = "no robot's value") -> float:
    """The cell as a finite float (or +inf with `allow_inf`: an unreachable goal's path length)
    within `limit` of zero (`what` a value beyond it is not)."""
    if not NUMBER.fullmatch(text):
        raise InputError(f"{path}: row {row}: column {column!r}: not a number ({text!r})")
    value = float(text)
    if math.isnan(value) or (math.isinf(value) and not (allow_inf and value > 0)):
        raise InputError(f"{path}: row {row}: column {column!r}: not a finite number ({text!r})")
    if math.isfinite(value) and not abs(value) <= limit:
        raise InputError(f"{path}: row {row}: column {column!r}: {text!r} is beyond ±{limit:g}, {what}")
    return value


def _records(name: str, data: bytes) -> list[tuple[int, list[str]]]:
    """The CSV records of `data`, each with the line of the file it starts on (a quoted cell
    may span lines); InputError naming the line of text that is not UTF-8 or of a record that
    does not parse."""
    try:  # utf-8-sig: a spreadsheet's byte-order mark
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        at = exc.start + (len(codecs.BOM_UTF8) if data.startswith(codecs.BOM_UTF8) else 0)  # counted after the mark
        line = data[:at].count(b"\n") + 1
        raise InputError(f"{name}: row {line}: not UTF-8 text (byte 0x{data[at]:02x}); save the log as UTF-8") from None
    reader = csv.reader(io.StringIO(text, newline=""))
    records: list[tuple[int, list[str]]] = []
    while True:
        start = reader.line_num + 1
        try:
            cells = next(reader)
        except StopIteration:
            return records
        except csv.Error as exc:
            raise InputError(f"{name}: row {start}: cannot read the row ({exc}: a quote not closed?)") from None
        records.append((start, cells))


def read_feature_log(path: str | Path) -> FeatureLog:
    """Read and validate one feature log."""
    name = str(path)
    data = read_input(path, "feature log", MAX_LOG_BYTES)
    rows = [(r, cells) for r, cells in _records(name, data) if any(c.strip() for c in cells)]
    if not rows:
        raise InputError(f"{name}: row 1: empty file (no header)")
    goals, index = _header(name, rows[0][0], [c.strip() for c in rows[0][1]])
    body = rows[1:]
    if not body:
        raise InputError(f"{name}: no data rows")
    goal_index = {g: k for k, g in enumerate(goals)}
    n, m = len(body), len(goals)
    t = np.empty(n)
    labels = np.empty(n, dtype=int)
    features = {f: np.empty((n, m)) for f in STEP_FEATURES}
    pose = np.empty((n, 3)) if "x" in index else None
    velocity = np.empty((n, 3)) if "vx" in index else None
    events: list[tuple[Indication, ...]] = []
    previous_t = ""
    for i, (r, cells) in enumerate(body):
        if len(cells) != len(index):
            raise InputError(f"{name}: row {r}: {len(cells)} cells, the header has {len(index)}")
        cell = [c.strip() for c in cells]
        t[i] = _number(name, r, "t", cell[index["t"]], limit=MAX_TIME, what="no clock's seconds")
        if i and t[i] <= t[i - 1]:
            raise InputError(f"{name}: row {r}: column 't': {cell[index['t']]} is not after the previous row's "
                             f"{previous_t} (rows must be in time order)")
        previous_t = cell[index["t"]]
        label = cell[index["label"]]
        if label and label not in goal_index:
            raise InputError(f"{name}: row {r}: column 'label': {label!r} is no goal (goals: {', '.join(goals)})")
        labels[i] = goal_index[label] if label else UNKNOWN_GOAL
        for f in STEP_FEATURES:
            for k, g in enumerate(goals):
                column = f"{g}.{f}"
                value = features[f][i, k] = _number(name, r, column, cell[index[column]], allow_inf=f == "path_length")
                if f in RANGES and not RANGES[f][0] - SLACK <= value <= RANGES[f][1] + SLACK:
                    raise InputError(f"{name}: row {r}: column {column!r}: {cell[index[column]]} is not {RANGES[f][2]}")
                if f == "angle" and abs(value - abs(features["bearing"][i, k])) > SLACK:
                    raise InputError(f"{name}: row {r}: column {column!r}: {cell[index[column]]} is not "
                                     f"|{g}.bearing| ({cell[index[f'{g}.bearing']]})")
        if pose is not None:
            pose[i] = [_number(name, r, c, cell[index[c]]) for c in POSE]
        if velocity is not None:
            velocity[i, :2] = [_number(name, r, c, cell[index[c]]) for c in VELOCITY]
            velocity[i, 2] = _number(name, r, OMEGA, cell[index[OMEGA]]) if OMEGA in index else math.nan
        events.append(_indication(name, r, cell, index))
    if (labels == UNKNOWN_GOAL).all():
        raise InputError(f"{name}: column 'label': every row is empty, so nothing can be scored")
    for array in features.values():
        array.setflags(write=False)  # every estimator sees the same rows
    return FeatureLog(name, goals, t, labels, features, pose, velocity, tuple(events))


def _indication(path: str, row: int, cell: list[str], index: dict[str, int]) -> tuple[Indication, ...]:
    if INDICATION[0] not in index:
        return ()
    texts = [cell[index[c]] for c in INDICATION]
    if not any(texts):
        return ()
    x, y = (_number(path, row, c, s) for c, s in zip(INDICATION, texts))
    return (Indication(x, y),)


def _triple(row: np.ndarray) -> tuple[float, float, float]:
    """A pose (x, y, yaw) or velocity (vx, vy, omega) row as Python floats."""
    a, b, c = map(float, row)
    return a, b, c


def _format(value: float, precision: int | None) -> str:
    return repr(float(value)) if precision is None else f"{value:.{precision}g}"


def _times(steps: Sequence[Step], precision: int | None) -> list[str]:
    """The steps' times as written: with `precision` significant digits, or more where fewer
    would repeat a time (the reader refuses a log not in time order), up to exact."""
    for digits in range(precision, 17) if precision is not None else ():
        texts = [f"{step.t:.{digits}g}" for step in steps]
        if all(float(a) < float(b) for a, b in zip(texts, texts[1:])):
            return texts
    return [repr(float(step.t)) for step in steps]


def write_feature_log(path: str | Path, steps: Sequence[Step], labels: Sequence[str | None],
                      precision: int | None = None) -> None:
    """Write steps and their true goal names (None or "" where unknown) as a feature log,
    atomically.

    Pose / velocity (/ omega) columns are written when every step has them, indication columns
    when any step has an event (one per row: the last). `precision` significant digits (default:
    exact); times get more where they would repeat.
    """
    if not steps or len(steps) != len(labels):
        raise ValueError("need one label per step and at least one step")
    if precision is not None and (isinstance(precision, bool) or not isinstance(precision, int)
                                  or not 1 <= precision <= 17):
        raise ValueError(f"precision: expected significant digits from 1 to 17 (or None: exact), got {precision!r}")
    if any(b.t <= a.t for a, b in zip(steps, steps[1:])):
        raise ValueError("steps must be in time order (the reader refuses a log that is not)")
    if all(label is None or label == "" for label in labels):
        raise ValueError("every label is unknown (the reader refuses a log with nothing to score)")
    goals = steps[0].goals
    if len(goals) < 2:
        raise ValueError("need at least 2 goals (the reader refuses a log with fewer)")
    with_pose = all(s.pose is not None for s in steps)
    with_velocity = all(s.velocity is not None for s in steps)
    with_omega = with_velocity and all(s.velocity is not None and math.isfinite(s.velocity[2]) for s in steps)
    with_events = any(s.events for s in steps)
    header = ["t", "label"] + (list(POSE) if with_pose else []) + (list(VELOCITY) if with_velocity else [])
    header += [OMEGA] if with_omega else []
    header += [f"{g}.{f}" for g in goals for f in STEP_FEATURES] + (list(INDICATION) if with_events else [])
    rows = []
    for step, label, t in zip(steps, labels, _times(steps, precision)):
        if step.goals != goals:
            raise ValueError("every step must have the same goals")
        unknown = label is None or label == ""
        if not unknown and label not in goals:
            raise ValueError(f"label {label!r} is not a goal name (goals: {', '.join(goals)})")
        row = [t, "" if unknown else label]
        row += [_format(v, precision) for v in step.pose] if with_pose and step.pose is not None else []
        row += [_format(v, precision) for v in step.velocity[:2]] if with_velocity and step.velocity is not None else []
        row += [_format(step.velocity[2], precision)] if with_omega and step.velocity is not None else []
        for k in range(len(goals)):
            row += [_format(getattr(step, f)[k], precision) for f in STEP_FEATURES]
        if with_events:
            last = step.events[-1] if step.events else None
            row += [_format(last.x, precision), _format(last.y, precision)] if last else ["", ""]
        rows.append(row)
    with atomic_path(path) as tmp, tmp.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(header)
        writer.writerows(rows)
