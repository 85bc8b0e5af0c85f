"""The `testbed` command line: one click group, one module per command under testbed/commands."""

from __future__ import annotations

import os
import signal
import sys
from typing import Iterator

import click

from testbed import __version__
from testbed.commands.bridge import bridge
from testbed.commands.check import check
from testbed.commands.compare import compare
from testbed.commands.drive import drive
from testbed.commands.estimators import estimators
from testbed.commands.record import record
from testbed.commands.replay import replay
from testbed.commands.run import run
from testbed.commands.score import score
from testbed.commands.show import show
from testbed.commands.train import train
from testbed.commands.worlds import worlds
from testbed.errors import InputError, RunFailed, Terminated
from testbed.files import inputs_protected, silence_closed_terminal


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="testbed")
def cli() -> None:
    """Testbed for recognising a teleoperator's navigational intent."""


cli.add_command(worlds)
cli.add_command(bridge)
cli.add_command(check)
cli.add_command(run)
cli.add_command(compare)
cli.add_command(estimators)
cli.add_command(score)
cli.add_command(show)
cli.add_command(train)
cli.add_command(record)
cli.add_command(replay)
cli.add_command(drive)


# joblib's resource tracker, a process of its own, warns of the semaphores of the workers a
# Ctrl-C stopped, which it then removes itself: noise after "testbed: interrupted".
QUIET_CHILD_WARNINGS = "ignore::UserWarning:joblib.externals.loky.backend.resource_tracker"


# SIGTERM (kill, a job scheduler) and SIGHUP (the terminal closed, ssh dropped) stop a command
# as Ctrl-C does: every clean-up runs, then one line and 128 + the signal's number.
TERMINATING = {signal.SIGTERM: "terminated", signal.SIGHUP: "hung up"}


def _terminate(signum, frame) -> None:
    if signum == signal.SIGHUP:  # the terminal is gone: what is still said there would fail
        silence_closed_terminal()
    raise Terminated(signum)


def _causes(exc: BaseException | None) -> Iterator[BaseException]:
    """`exc` and the exceptions it was raised from or during, each once (a chain may loop)."""
    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        yield exc
        exc = exc.__cause__ or exc.__context__


def _interrupted(exc: BaseException) -> bool:
    """Whether `exc` came of an interruption: a compiled extension interrupted while it
    initialises raises ImportError from the KeyboardInterrupt or Terminated."""
    return any(isinstance(e, (KeyboardInterrupt, Terminated, click.exceptions.Abort)) for e in _causes(exc))


def _stopped_by(exc: BaseException) -> Terminated | None:
    """The Terminated (or None for a Ctrl-C) behind an interruption `exc`."""
    return next((e for e in _causes(exc) if isinstance(e, Terminated)), None)


def _command_path(argv: list[str] | None) -> str:
    """`testbed COMMAND` for the command `argv` names (click raises some usage errors, such as
    an option without its value, with no context to tell), else `testbed`."""
    command = next((a for a in (sys.argv[1:] if argv is None else argv) if not a.startswith("-")), None)
    return f"testbed {command}" if command in cli.commands else "testbed"


def main(argv: list[str] | None = None) -> None:
    """Entry point: bad input, or a file that cannot be written, prints one line and exits 2,
    never a traceback; Ctrl-C exits 130, SIGTERM 143 and SIGHUP 129, leaving no half-written file.
    Called with `argv` (from Python), it leaves the signal handlers and the environment as they were."""
    saved = _process_state() if argv is not None else None
    filters = os.environ.get("PYTHONWARNINGS", "")
    if QUIET_CHILD_WARNINGS not in filters:  # the child processes read it when they start
        os.environ["PYTHONWARNINGS"] = ",".join(filter(None, (filters, QUIET_CHILD_WARNINGS)))
    # loky turns on the fault handler in its workers unless this is set (empty: off): a worker
    # that crashes is the parent's one-line error, not a stack dump before it
    os.environ.setdefault("PYTHONFAULTHANDLER", "")
    for signum in TERMINATING:
        if signal.getsignal(signum) is not signal.SIG_IGN:  # `nohup testbed ...` keeps ignoring SIGHUP
            signal.signal(signum, _terminate)
    try:
        with inputs_protected():  # no output of a command may replace a file it reads
            cli.main(args=argv, prog_name="testbed", standalone_mode=False)
    except Terminated as exc:
        _exit_stopped(exc)
    except InputError as exc:
        click.echo(f"testbed: error: {exc}", err=True)
        sys.exit(2)
    except RunFailed as exc:
        click.echo(f"testbed: error: {exc}", err=True)
        sys.exit(1)
    except OSError as exc:
        where = exc.filename or _failed_stdout(exc)
        if where is None:
            raise
        click.echo(f"testbed: error: {where}: {exc.strerror or exc}", err=True)  # e.g. disk full
        sys.exit(2)
    except click.exceptions.Abort:
        click.echo("testbed: interrupted", err=True)
        sys.exit(130)
    except click.UsageError as exc:
        if isinstance(exc, getattr(click.exceptions, "NoArgsIsHelpError", ())):
            exc.show()  # bare `testbed`: the help, as click gives it
            sys.exit(exc.exit_code)
        where = exc.ctx.command_path if exc.ctx is not None else _command_path(argv)
        click.echo(f"testbed: error: {exc.format_message()} (see '{where} --help')", err=True)
        sys.exit(exc.exit_code)
    except click.ClickException as exc:
        exc.show()
        sys.exit(exc.exit_code)
    except click.exceptions.Exit as exc:
        sys.exit(exc.exit_code)
    except Exception as exc:
        if not _interrupted(exc):
            raise
        _exit_stopped(_stopped_by(exc))
    finally:
        if saved is not None:
            _restore(saved)
        else:  # this process is the command, and it is done: a signal during the
            for signum in (signal.SIGINT, *TERMINATING):  # shutdown (loky's workers) has nothing left to stop
                signal.signal(signum, signal.SIG_IGN)
    sys.exit(0)


def _process_state() -> tuple[dict, dict]:
    """What `main` changes in the process: the terminating signals' handlers and two variables."""
    return ({signum: signal.getsignal(signum) for signum in TERMINATING},
            {name: os.environ.get(name) for name in ("PYTHONWARNINGS", "PYTHONFAULTHANDLER")})


def _restore(state: tuple[dict, dict]) -> None:
    handlers, variables = state
    for signum, handler in handlers.items():
        if handler is not None:  # None: set outside Python, which Python cannot set again
            signal.signal(signum, handler)
    for name, value in variables.items():
        if value is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = value


def _failed_stdout(exc: OSError) -> str | None:
    """"standard output" when `exc` came from a command's output line (click.echo) to it, e.g.
    on a full disk: the one OSError that names no file."""
    tb = exc.__traceback__
    while tb is not None:
        frame = tb.tb_frame
        if frame.f_code.co_name == "echo" and frame.f_globals.get("__name__") == "click.utils":
            try:
                return "standard output" if frame.f_locals["file"].fileno() == 1 else None
            except (KeyError, AttributeError, OSError, ValueError):  # io.UnsupportedOperation is a ValueError
                return None
        tb = tb.tb_next
    return None


def _exit_stopped(terminated: Terminated | None) -> None:
    """One line and 128 + the signal: SIGINT (`terminated` None) or the Terminated's signal."""
    if terminated is None:
        signum = signal.SIGINT
    else:
        signum = terminated.args[0] if terminated.args else signal.SIGTERM
    click.echo(f"testbed: {TERMINATING.get(signum, 'interrupted')}", err=True)
    sys.exit(128 + signum)
