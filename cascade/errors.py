"""Exceptions of the cascade level: one root, subclasses that carry their context."""

from __future__ import annotations


class CascadeError(Exception):
    """Root of every error raised by the ``cascade`` package."""


class ConfigError(CascadeError, ValueError):
    """A chain configuration file is invalid.

    Attributes:
        file: Path of the file as given.
        line: 1-based line of the offending entry (``None`` when unknown).
        field: Dotted field path, e.g. ``modules[2].stiffness_bar``.
        reason: What is wrong and what was expected.
    """

    def __init__(self, file: str, line: int | None, field: str, reason: str) -> None:
        self.file = file
        self.line = line
        self.field = field
        self.reason = reason
        where = f"{file}:{line}" if line is not None else file
        super().__init__(f"{where}: {field}: {reason}" if field else f"{where}: {reason}")


class InputFileError(CascadeError, ValueError):
    """A data file (point cloud, reference table) is missing or malformed.

    Attributes:
        file: Path of the file.
        row: 1-based row in the file (``None`` when the whole file is at fault).
        column: Column name (``None`` when not column-specific).
        reason: What is wrong.
    """

    def __init__(self, file: str, reason: str, row: int | None = None,
                 column: str | None = None) -> None:
        self.file = file
        self.row = row
        self.column = column
        self.reason = reason
        where = file
        if row is not None:
            where += f":{row}"
        if column is not None:
            where += f" column '{column}'"
        super().__init__(f"{where}: {reason}")
