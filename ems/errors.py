"""Error types for user mistakes.

Every error raised for bad user input is an :class:`EmsInputError`: it names
where the problem is (file, row, column or parameter) and what was expected,
so the command line can print it without a traceback.
"""

from __future__ import annotations


class EmsInputError(ValueError):
    """Bad user input: a file, a parameter or a command-line value.

    Parameters
    ----------
    message : str
        What is wrong and what was expected.
    source : str, optional
        File path or parameter name the problem is in.
    row : int, optional
        1-based line number in the file.
    column : str, optional
        Column name (or key) the problem is in.
    parameter : str, optional
        Parameter or command-line option the problem is in.
    """

    def __init__(self, message: str, *, source: str | None = None,
                 row: int | None = None, column: str | None = None,
                 parameter: str | None = None):
        self.source = source
        self.row = row
        self.column = column
        self.parameter = parameter
        self.reason = message
        where = []
        if source is not None:
            where.append(str(source))
        if row is not None:
            where.append(f"line {row}")
        if column is not None:
            where.append(f"column '{column}'")
        if parameter is not None:
            where.append(f"parameter '{parameter}'")
        prefix = ", ".join(where)
        super().__init__(f"{prefix}: {message}" if prefix else message)


class CycleFileError(EmsInputError):
    """A drive-cycle file cannot be read or fails validation."""


class EmsResourceError(EmsInputError):
    """A request whose estimated memory, run count or step count is past a documented limit.

    An input error (exit status 2): the message gives the estimate, the
    limit and the command-line flag that lifts it.
    """


#: Exit statuses of the ``ems`` command (README, "Exit statuses").
EXIT_OK = 0
#: The environment failed: a file system, memory or network error.
EXIT_ENVIRONMENT = 1
#: Bad input: a file, a parameter, a command-line value, or a limit refused.
EXIT_INPUT = 2
#: Interrupted by Ctrl-C (128 + SIGINT).
EXIT_INTERRUPTED = 130
