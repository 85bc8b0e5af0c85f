"""Reports of a run: the printed table, results.json, per-trial CSVs and PNG plots."""

from __future__ import annotations

import csv
import io
import json
import math
import textwrap
from pathlib import Path
from typing import TYPE_CHECKING, Iterable, Sequence

import numpy as np

from testbed.files import staged_output, write_atomic
from testbed.runner import RunResult, TrialResult

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure


def fmt(value: float | None, digits: int) -> str:
    """`value` with `digits` decimals, or "-" for None or a value that is not finite."""
    return "-" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def bar_heights(means: Iterable[float | None], sds: Iterable[float | None]) -> tuple[np.ndarray, np.ndarray]:
    """Bar heights and error bars to plot: no bar (NaN) where the mean is NaN, i.e. nothing was
    scored, rather than a bar of 0 that would read as a perfect log-loss; no error bar (NaN)
    where the SD is undefined (a single trial), rather than one of 0."""
    heights = np.array([math.nan if v is None else v for v in means], dtype=float)
    errors = np.array([math.nan if v is None else v for v in sds], dtype=float)
    return heights, np.where(np.isnan(heights), np.nan, errors)


def wrapped(text: str, width_in: float, fontsize: float = 10.0) -> str:
    """`text` broken into lines that fit `width_in` inches at `fontsize` points (a long world
    name in a title or under a bar group)."""
    return textwrap.fill(text, max(int(width_in * 72 / (0.6 * fontsize)), 8))


def percent_ticks(ax: Axes) -> None:
    """Ticks of a percentage axis at 100 % at most, however much room above the bars holds."""
    ax.set_yticks([t for t in ax.get_yticks() if 0 <= t <= 100])


def trials_text(n: int) -> str:
    """"1 trial", "20 trials"."""
    return f"{n} trial{'' if n == 1 else 's'}"


def params_note(set_params: dict[str, dict]) -> list[str]:
    """The line under a table that says which parameters `--param` set (none: no line)."""
    if not any(set_params.values()):
        return []
    parts = [f"{name} " + ", ".join(f"{k}={json.dumps(v)}" for k, v in given.items())
             for name, given in set_params.items() if given]
    return [f"Parameters set: {'; '.join(parts)}; the rest at their defaults."]


def run_table(result: RunResult) -> str:
    """estimator | accuracy M (SD) % | log-loss M (SD), one row per estimator."""
    header = ("estimator", "accuracy M (SD) %", "log-loss M (SD)")
    rows = []
    for name in result.estimators:
        s = result.summary(name)
        rows.append((
            name if s["n"] == len(result.trials) else f"{name} (n = {s['n']})",
            f"{fmt(s['accuracy']['mean'], 2)} ({fmt(s['accuracy']['sd'], 2)})",
            f"{fmt(s['log_loss']['mean'], 3)} ({fmt(s['log_loss']['sd'], 3)})",
        ))
    widths = [max(len(r[i]) for r in (header, *rows)) for i in range(3)]
    line = "  ".join("{:<%d}" % w for w in widths)
    n = len(result.trials)
    out = [f"{result.world}: {trials_text(n)}", line.format(*header), line.format(*("-" * w for w in widths))]
    out += [line.format(*r) for r in rows]
    return "\n".join(out + params_note(result.set_params))


SUMMARY_PLOTS = {"accuracy": "accuracy (%)", "log_loss": "log-loss (-log10 p)"}
"""The summary plots of a run or a comparison: metric -> axis label."""


def trial_csv(result: RunResult, index: int) -> str:
    """t, true goal, then each estimator's probability of each goal (exact, `repr`; empty where
    it failed)."""
    tr = result.trials[index]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["t", "true_goal", *[f"{n}.{g}" for n in result.estimators for g in tr.goals]])
    for i, t in enumerate(tr.t):
        row = [f"{t:.3f}", tr.goals[tr.labels[i]] if tr.labels[i] >= 0 else ""]
        for n in result.estimators:
            p = tr.outcomes[n].probabilities
            row += [repr(float(v)) for v in p[i]] if p is not None else [""] * len(tr.goals)
        w.writerow(row)
    return buf.getvalue()


def run_output_names(labels: Sequence[str]) -> list[str]:
    """The files `write_run` writes for trials `labels`."""
    return ["results.json", *(f"trial-{label}.csv" for label in labels), *(f"{m}.png" for m in SUMMARY_PLOTS),
            *(f"trial-{label}.png" for label in labels)]


def write_run(result: RunResult, folder: str | Path) -> list[Path]:
    """results.json, one CSV per trial, and the plots, replacing earlier ones all together
    (`files.staged_output`); returns what was written."""
    with staged_output(folder) as stage:
        write_atomic(stage / "results.json", to_json(result.as_dict()))
        for i, tr in enumerate(result.trials):
            write_atomic(stage / f"trial-{tr.label}.csv", trial_csv(result, i))
        written = [stage / "results.json", *(stage / f"trial-{tr.label}.csv" for tr in result.trials),
                   *plot_run(result, stage)]
    return [Path(folder) / p.name for p in written]


def to_json(obj: object) -> str:
    """JSON text with NaN and infinities (e.g. the SD of a single trial) as null."""
    return json.dumps(_finite(obj), indent=2, allow_nan=False) + "\n"


def _finite(obj):
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if isinstance(obj, (np.floating, np.integer)):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _bars(ax, names, means, sds, ylabel, title, width_in):
    xs = np.arange(len(names))
    heights, errors = bar_heights(means, sds)
    ax.bar(xs, heights, yerr=errors, capsize=4, color="#4c72b0", alpha=0.85)
    ax.set_xticks(xs, names, rotation=20)
    ax.set_ylabel(ylabel)
    ax.set_title(wrapped(title, width_in, 12))
    ax.grid(axis="y", alpha=0.3)


def plot_run(result: RunResult, out: Path) -> list[Path]:
    """Accuracy and log-loss bars with SD error bars, and probabilities over time per trial."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    written = []
    names = result.estimators
    summaries = {n: result.summary(n) for n in names}
    labels = [n if summaries[n]["n"] == len(result.trials) else f"{n} (n = {summaries[n]['n']})" for n in names]
    for metric, ylabel in SUMMARY_PLOTS.items():
        values = [summaries[n][metric] for n in names]
        width_in = 1.4 * len(names) + 2.5
        fig, ax = plt.subplots(figsize=(width_in, 3.6), layout="constrained")
        _bars(ax, labels, [v["mean"] for v in values], [v["sd"] for v in values], ylabel,
              f"{result.world}: {metric.replace('_', '-')} over {trials_text(len(result.trials))} (M, SD)", width_in - 1)
        if metric == "accuracy":
            percent_ticks(ax)
        path = out / f"{metric}.png"
        save_png(fig, path)
        written.append(path)
    for tr in result.trials:
        colours, shown, legend_title = goal_colours(tr, names)
        fig, axes = plt.subplots(len(names), 1, figsize=(9, 1.9 * len(names) + 0.6), sharex=True, squeeze=False,
                                 layout="constrained")
        for ax, name in zip(axes[:, 0], names):
            p = tr.outcomes[name].probabilities
            if p is None:
                ax.text(0.5, 0.5, f"failed: {tr.outcomes[name].error}", ha="center", transform=ax.transAxes, fontsize=8)
            else:
                for j, g in enumerate(tr.goals):
                    ax.plot(tr.t, p[:, j], label=g, lw=1.4 if colours[j] != OTHER_GOALS else 0.8, color=colours[j])
            known = tr.labels >= 0
            if known.any():
                ax.scatter(tr.t[known], np.full(known.sum(), 1.04), c=[colours[k] for k in tr.labels[known]], s=4,
                           marker="s", clip_on=False)
            ax.set_ylim(0, 1.08)
            ax.set_ylabel(name)
            ax.grid(alpha=0.3)
        # the goal colours, also when the top estimator failed and drew nothing; beside the
        # panels, where it hides neither a curve nor the strip
        goal_lines = [Line2D([], [], color=colours[j], lw=1.4, label=tr.goals[j]) for j in shown]
        fig.legend(handles=goal_lines, loc="outside right upper", fontsize=8, title=legend_title, title_fontsize=8,
                   ncol=math.ceil(len(goal_lines) / 8))  # columns of 8: the height of one panel
        axes[0, 0].set_title(wrapped(f"{result.world} {tr.label}: p(goal) over time (top strip: true goal colour)", 7, 12))
        axes[-1, 0].set_xlabel("time (s)")
        path = out / f"trial-{tr.label}.png"
        save_png(fig, path)
        written.append(path)
    return written


OTHER_GOALS = "#d4d4d4"  # beyond 20 goals, those that mattered least


def goal_colours(trial: TrialResult, names: Sequence[str]) -> tuple[list, list[int], str]:
    """A trial plot's colour per goal, the goals its legend names, and the legend's title.
    Up to ten goals matplotlib's ten colours (C0-C9), up to 20 tab20's; with more, tab20's
    18 that are not grey go to the goals that mattered most (the true goals first, then by the
    highest probability in any panel) and the rest are grey."""
    import matplotlib

    n = len(trial.goals)
    if n <= 10:
        return [f"C{k}" for k in range(n)], list(range(n)), "goal"
    tab20 = [matplotlib.colormaps["tab20"](k) for k in range(20)]  # a ListedColormap: its 20 colours
    if n <= len(tab20):
        return tab20[:n], list(range(n)), "goal"
    del tab20[14:16]  # its greys
    peak = np.zeros(n)
    for name in names:
        p = trial.outcomes[name].probabilities
        if p is not None and len(p):
            peak = np.maximum(peak, p.max(axis=0))
    peak[trial.labels[trial.labels >= 0]] = np.inf  # true goals first
    shown = sorted(np.argsort(-peak, kind="stable")[:len(tab20)].tolist())
    colours: list = [OTHER_GOALS] * n
    for colour, k in zip(tab20, shown):
        colours[k] = colour
    return colours, shown, f"goal ({len(shown)} of {n};\nthe rest grey)"


def save_png(fig: Figure, path: Path) -> None:
    """Write a matplotlib figure as a PNG atomically and close it."""
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    write_atomic(path, buf.getvalue())
