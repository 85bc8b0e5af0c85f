"""Trained models of learned estimators: where they are cached, training a forest model
(`testbed.forest`) on first use (once, however many processes want it at the same time),
progress bars over a training run, and the checks of the training parameters. MLOII and
mloii-bayes use it; a plugin's learned estimator can too (docs/plugins.md).
"""

from __future__ import annotations

import sys
from contextlib import nullcontext
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

from testbed.errors import InputError
from testbed.estimator import Estimator, check_number
from testbed.protocol import MAX_SEED, MAX_TREES, MAX_TRIALS

if TYPE_CHECKING:
    from tqdm import tqdm

    from testbed.forest import ForestModel


def cache_dir() -> Path:
    """Where trained models are cached: user_cache_dir("testbed")/models."""
    from testbed.files import cache_folder

    return cache_folder("models")


def cached_or_trained(path: Path, title: str, train: Callable[[], Any], describe: Callable[[Any], str], *,
                      retrain: bool, quiet: bool, check: Callable[[Any], object] | None = None,
                      duration: str = "a minute or less", cached: bool = True) -> ForestModel:
    """The model at `path` when it loads and passes `check`, else `train()`'s, written to
    `path`; `retrain` skips the file. Says on stderr why it trains, how long that takes
    (`duration`), what it trained (`describe(model)`) and where it went. Where the cache
    (`cached`) cannot be written, the model is trained for this run only, and stderr says so; a
    file the user named that cannot be written is an InputError, before the training.
    Processes that want the same cached model at once take turns: the later ones load what the
    first trained."""
    from testbed.files import exclusive, is_file, output_file
    from testbed.forest import load_model, save_model

    def stored() -> tuple[Any, str, bool]:
        """The usable model at `path`, or None, why it is not, and whether that is a problem
        (a damaged or stale file: said even with `quiet`)."""
        if retrain:
            return None, "retraining as asked", False
        if not is_file(path):
            return None, "no trained model yet", False
        try:
            model = load_model(path)
            if check is not None:
                check(model)
            return model, "", False
        except InputError as exc:
            return None, f"cached model unusable ({exc})", True

    model, reason, problem = stored()
    if model is not None:
        return model
    try:
        output_file(path)
        unwritable = None
    except InputError as exc:
        if not cached:
            raise
        unwritable = exc

    def waiting() -> None:
        if not quiet:
            print(f"{title}: another testbed process is training this model; waiting for it", file=sys.stderr)

    shared = cached and unwritable is None
    with exclusive(path.with_name(path.name + ".lock"), waiting) if shared else nullcontext():
        if shared:
            model, reason, problem = stored()  # trained by the process waited for
            if model is not None:
                return model
        if unwritable is not None:
            print(f"{title}: {reason}; training it now for this run only ({duration}): cannot cache it: {unwritable}",
                  file=sys.stderr)
        elif problem or not quiet:
            keep = "once: then it is cached" if cached else f"into {path}"
            print(f"{title}: {reason}; training it now ({duration}, {keep})", file=sys.stderr)
        model = train()
        saved = unwritable is None
        if saved:
            try:
                save_model(model, path)
            except OSError as exc:
                if not cached:
                    raise
                saved = False
                print(f"{title}: the model is used for this run only: cannot cache it ({exc.filename}: "
                      f"{exc.strerror or exc})", file=sys.stderr)
        if not quiet:
            where = path if saved else "for this run only"
            print(f"{title}: trained model {where}: {describe(model)}", file=sys.stderr)
    return model


class TrainingProgress:
    """tqdm bars on stderr for a training run's stages ("drive": trials, "fit": fits), each
    closed when its count reaches its total, and any left when the `with` block ends (an error
    line then starts a line of its own); nothing when quiet."""

    def __init__(self, quiet: bool, title: str):
        self.quiet = quiet
        self.title = title
        self.bars: dict[str, tqdm] = {}

    def __call__(self, stage: str, done: int, total: int) -> None:
        if self.quiet:
            return
        from tqdm import tqdm

        bar = self.bars.get(stage)
        if bar is None:
            label, unit = ("driving", "trial") if stage == "drive" else ("fitting", "fit")
            bar = self.bars[stage] = tqdm(total=total, desc=f"{self.title}: {label}", unit=unit, file=sys.stderr,
                                          leave=False)
        bar.update(done - bar.n)
        if done >= total:
            bar.close()

    def __enter__(self) -> TrainingProgress:
        return self

    def __exit__(self, *exc: object) -> None:
        for bar in self.bars.values():
            bar.close()  # a second close does nothing


def check_training_params(estimator: Estimator) -> None:
    """Check the training parameters of a learned estimator: trials, seed and n_estimators."""
    check_number("trials", estimator.trials, 1, MAX_TRIALS, integer=True)
    check_number("seed", estimator.seed, 0, MAX_SEED, integer=True)
    check_number("n_estimators", estimator.n_estimators, 1, MAX_TREES, integer=True)
