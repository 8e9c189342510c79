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
