"""Errors the user can fix: bad input files, settings or folders.

The CLI prints such an error as one line and exits 2; anything else is a bug
and keeps its traceback.
"""


class InputError(ValueError):
    """Bad input named precisely: the message says which file/field and why."""
