"""Bad input, and the user's stops: the exception types every layer shares.

The CLI prints an InputError's message on one line and exits 2, a RunFailed's and exits 1. `STOPS` are the user's
(Ctrl-C, and SIGTERM as the CLI raises it): code that turns whatever a plugin raises into that
plugin's failure lets these through.
"""


class InputError(Exception):
    """Bad input (a file, a field, an option): the message names where and what is wrong."""


class RunFailed(Exception):
    """A run that cannot go on, through no fault of the input (a worker process died): the
    CLI prints its message on one line and exits 1."""


class Terminated(BaseException):
    """SIGTERM or SIGHUP (its number the argument), raised in the main thread so that every
    clean-up runs as it does for Ctrl-C."""


STOPS = (KeyboardInterrupt, Terminated)
