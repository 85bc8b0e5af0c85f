"""The one exception type for bad input: the CLI prints its message on one line and exits 2."""


class InputError(Exception):
    """Bad input (a file, a field, an option): the message names where and what is wrong."""
