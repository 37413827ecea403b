"""Errors a user can cause, reported as one line (CLI exit code 2)."""


class UserError(ValueError):
    """Bad input from the user: a config key, a parameter value, a data file.

    The CLI prints ``str(error)`` as a single line and exits with code 2.
    """
