"""`testbed compare`: the MLOII paper's Table 1 over several scenarios, with pairwise tests."""

from __future__ import annotations

import csv
import io
import itertools
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from testbed.files import staged_output, write_atomic
from testbed.report import SUMMARY_PLOTS, bar_heights, fmt, params_note, percent_ticks, save_png, to_json, trials_text, wrapped
from testbed.runner import RunResult
from testbed.stats import PairedTest, paired_test

METRICS = ("accuracy", "log_loss")


def pairwise_tests(result: RunResult) -> list[PairedTest]:
    """Every pair of estimators on both metrics, over the trials where both succeeded."""
    tests = []
    for a, b in itertools.combinations(result.estimators, 2):
        for metric in METRICS:
            va, vb = result.metric_values(a, metric), result.metric_values(b, metric)
            keep = np.isfinite(va) & np.isfinite(vb)
            tests.append(paired_test(a, b, metric, va[keep], vb[keep]))
    return tests


@dataclass(frozen=True)
class Compared:
    """One scenario's run with its pairwise tests, computed once for the table, JSON and figures."""

    result: RunResult
    tests: list[PairedTest]


def compare_results(results: list[RunResult]) -> list[Compared]:
    """Each world's run with the paired tests of every pair of its estimators."""
    return [Compared(r, pairwise_tests(r)) for r in results]


def comparison_dict(compared: list[Compared]) -> dict:
    """The JSON of `testbed compare --json`."""
    scenarios = {}
    for c in compared:
        r = c.result
        summary = {n: {k: r.summary(n)[k] for k in (*METRICS, "n")} for n in r.estimators}
        scenarios[r.world] = {
            "trials": len(r.trials),
            "estimators": summary,
            "tests": [t.as_dict() for t in c.tests],
        }
    first = compared[0].result if compared else None
    run = dict(first.provenance) if first else {}
    if run:  # one entry for the whole comparison, with every scenario's world (and bags, if read)
        run["worlds"] = {w: d for c in compared for w, d in c.result.provenance.get("worlds", {}).items()}
        if "bags" in run:
            run["bags"] = [b for c in compared for b in c.result.provenance.get("bags", [])]
    return {"scenarios": scenarios, "parameters": first.parameters if first else {}, "run": run}


def trials_csv(compared: list[Compared]) -> str:
    """compare-trials.csv: one row per scenario, trial and estimator with the per-trial values
    behind every mean, SD and test (empty, with the error, where the estimator failed)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["scenario", "trial", "operator", "seed", "estimator", "accuracy", "log_loss", "error"])
    for c in compared:
        r = c.result
        for name in r.estimators:
            for row in r.per_trial(name):
                scored = "error" not in row
                w.writerow([r.world, row["trial"], row["operator"], row["seed"], name,
                            repr(row["accuracy"]) if scored else "", repr(row["log_loss"]) if scored else "",
                            row.get("error", "")])
    return buf.getvalue()


def markdown_table(compared: list[Compared]) -> str:
    """Table 1's layout: per scenario, each estimator's M and SD, then each pair's tests."""
    lines = [
        "| Scenario & method | accuracy (%) | test statistic | p-value (accuracy) | log-loss | test statistic | p-value (log-loss) |",
        "|---|---|---|---|---|---|---|",
    ]
    for c in compared:
        r = c.result
        lines.append(f"| **{r.world}** ({trials_text(len(r.trials))}) | | | | | | |")
        scored = {n: r.scored_trials(n) for n in r.estimators}
        for n in r.estimators:
            s = r.summary(n)
            short = f" (n = {scored[n]})" if scored[n] != len(r.trials) else ""
            lines.append(
                f"| {n}{short} | M = {fmt(s['accuracy']['mean'], 2)}, SD = {fmt(s['accuracy']['sd'], 2)} | - | - "
                f"| M = {fmt(s['log_loss']['mean'], 3)}, SD = {fmt(s['log_loss']['sd'], 3)} | - | - |"
            )
        for acc, loss in zip(c.tests[0::2], c.tests[1::2]):
            both = r.scored_trials(acc.a, acc.b)
            short = f" (n = {both})" if both != len(r.trials) else ""
            lines.append(
                f"| {acc.a} vs {acc.b}{short} | - | {acc.statistic_text()} | {acc.p_text()} "
                f"| - | {loss.statistic_text()} | {loss.p_text()} |"
            )
    lines.append("")
    lines.append("N.S. non-significant, * p < .05, ** p < .01, *** p < .001; - no test (fewer than 3 trials "
                 "scored by both). Paired t-test where the differences pass Shapiro-Wilk (p >= .05), otherwise "
                 "Wilcoxon signed-rank (Z). t and Z are signed as A - B (positive: A higher); p two-sided, not "
                 "corrected for multiple comparisons. n: trials scored, where an estimator failed in some.")
    lines += ["", *differences_table(compared)]
    note = params_note(compared[0].result.set_params) if compared else []
    lines += [""] + note if note else []
    return "\n".join(lines) + "\n"


def differences_table(compared: list[Compared]) -> list[str]:
    """How large each pair's differences are: the estimate of A - B beside its test, with its
    95 % confidence interval and effect size (`stats.paired_test`)."""
    lines = [
        "| Scenario: A vs B | accuracy A - B (%) [95 % CI] | effect size | log-loss A - B [95 % CI] | effect size |",
        "|---|---|---|---|---|",
    ]
    for c in compared:
        for acc, loss in zip(c.tests[0::2], c.tests[1::2]):
            lines.append(f"| {c.result.world}: {acc.a} vs {acc.b} | {_difference(acc, 2)} | {_effect(acc)} "
                         f"| {_difference(loss, 3)} | {_effect(loss)} |")
    lines.append("")
    lines.append("Beside a paired t-test the mean difference, its t interval and Cohen's d_z (mean / SD of the "
                 "differences); beside a Wilcoxon test the Hodges-Lehmann estimate, its distribution-free interval "
                 "and r = Z / sqrt(n). - where there is no test or too few trials for a 95 % interval.")
    return lines


def _difference(test: PairedTest, digits: int) -> str:
    if test.difference is None:
        return "-"
    ci = "" if test.ci_low is None else f" [{fmt(test.ci_low, digits)}, {fmt(test.ci_high, digits)}]"
    return f"{fmt(test.difference, digits)}{ci}"


def _effect(test: PairedTest) -> str:
    if test.effect_size is None:
        return "-"
    return f"{'d' if test.test == 'paired-t' else 'r'} = {test.effect_size:.2f}"


def plot_comparison(compared: list[Compared], out: Path) -> list[Path]:
    """Accuracy and log-loss per scenario: grouped bars with SD and significance marks."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    results = [c.result for c in compared]
    names = results[0].estimators if results else []
    width = 0.8 / max(len(names), 1)
    for metric, ylabel in SUMMARY_PLOTS.items():
        width_in = max(2.2 * len(results) + 3, 8.0)
        fig, ax = plt.subplots(figsize=(width_in, 4.2), layout="constrained")
        top = 0.0
        for k, name in enumerate(names):
            summaries = [r.summary(name) for r in results]
            means, sds = bar_heights([s[metric]["mean"] for s in summaries], [s[metric]["sd"] for s in summaries])
            xs = np.arange(len(results)) + (k - (len(names) - 1) / 2) * width
            ax.bar(xs, means, width, yerr=sds, capsize=3, label=name)
            top = max(top, float(np.nanmax(means + np.nan_to_num(sds), initial=0.0)))
            for x, s, r in zip(xs, summaries, results):  # a bar over fewer trials, or none, says so
                if s["n"] < len(r.trials):
                    ax.annotate(f"n = {s['n']}", (x, 0), xytext=(0, 3), textcoords="offset points", rotation=90,
                                ha="center", va="bottom", fontsize=7)
        shown = 0
        for i, c in enumerate(compared):
            marks = [t for t in c.tests if t.metric == metric and names[0] in (t.a, t.b) and t.p is not None]
            shown = max(shown, len(marks))
            text = "\n".join(f"{t.b if t.a == names[0] else t.a}: {t.stars}" for t in marks)
            ax.text(i, top * 1.03, text, ha="center", va="bottom", fontsize=7)
        slot_in = 0.75 * width_in / max(len(results), 1)
        ax.set_xticks(np.arange(len(results)), [wrapped(r.world, slot_in) for r in results])
        ax.set_ylim(0, top * (1.12 + 0.075 * shown) if top > 0 else 1)
        if metric == "accuracy":
            percent_ticks(ax)
        ax.set_ylabel(ylabel)
        ax.set_title(f"{metric.replace('_', '-')} per scenario (M, SD); marks: each estimator vs {names[0]}")
        fig.legend(fontsize=8, loc="outside right center")
        ax.grid(axis="y", alpha=0.3)
        path = out / f"compare-{metric}.png"
        save_png(fig, path)
        written.append(path)
    return written


COMPARISON_OUTPUTS = ("compare.md", "compare.json", "compare-trials.csv", *(f"compare-{m}.png" for m in SUMMARY_PLOTS))
"""The files `write_comparison` writes."""


def write_comparison(compared: list[Compared], folder: str | Path) -> list[Path]:
    """compare.md, compare.json, compare-trials.csv and the two figures, replacing earlier ones all together
    (`files.staged_output`); returns what was written."""
    with staged_output(folder) as stage:
        write_atomic(stage / "compare.md", markdown_table(compared))
        write_atomic(stage / "compare.json", to_json(comparison_dict(compared)))
        write_atomic(stage / "compare-trials.csv", trials_csv(compared))
        written = [stage / "compare.md", stage / "compare.json", stage / "compare-trials.csv",
                   *plot_comparison(compared, stage)]
    return [Path(folder) / p.name for p in written]
