"""Summary tables for docs/estimators.md from `testbed compare --out DIR` results.

For every compare.json given, one markdown table: accuracy M (SD) % and log-loss M per scenario
and estimator, and whether the first estimator beats every other on each metric there (higher
accuracy, lower log-loss).

    python tools/estimator_tables.py docs/results/mloii-bayes/seed1/compare.json ...
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def table(path: Path) -> str:
    """The markdown summary of one compare.json."""
    scenarios = json.loads(path.read_text())["scenarios"]
    names = list(next(iter(scenarios.values()))["estimators"])
    first, others = names[0], names[1:]
    lines = [f"| scenario | {' | '.join(names)} | {first}: higher accuracy than all | lower log-loss than all |",
             "|---|" + "---|" * (len(names) + 2)]
    for scenario, result in scenarios.items():
        est = result["estimators"]
        cells = [f"{est[n]['accuracy']['mean']:.1f} ({est[n]['accuracy']['sd']:.1f}) / {est[n]['log_loss']['mean']:.3f}"
                 for n in names]
        acc = all(est[first]["accuracy"]["mean"] > est[o]["accuracy"]["mean"] for o in others)
        loss = all(est[first]["log_loss"]["mean"] < est[o]["log_loss"]["mean"] for o in others)
        lines.append(f"| {scenario} | {' | '.join(cells)} | {'yes' if acc else '**no**'} | {'yes' if loss else '**no**'} |")
    return "\n".join(lines)


def main() -> None:
    """Print the table of each compare.json given on the command line."""
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    for arg in sys.argv[1:]:
        print(f"`{arg}` (accuracy M (SD) % / log-loss M):\n")
        print(table(Path(arg)))
        print()


if __name__ == "__main__":
    main()
