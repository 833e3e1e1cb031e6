"""Exceptions of the cascade level: one root, subclasses that carry their context."""

from __future__ import annotations

from pneutrunk.modules.errors import DataFileError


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


class InputFileError(CascadeError, DataFileError):
    """A cascade-level data file (e.g. a run log) is missing or malformed.

    Same attributes as :class:`pneutrunk.modules.errors.DataFileError` (file, row, column, reason).
    """
