"""The two kinds of failure the CLI reports: a user's bad input (exit 2) and a runtime failure (1)."""


class UserError(Exception):
    """Bad input: a wrong argument, a missing or malformed file. Exit status 2, one line."""

    exit_status = 2


class RuntimeFailure(Exception):
    """Something failed while doing the work (device gone, write failed). Exit status 1."""

    exit_status = 1
