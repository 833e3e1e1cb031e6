"""Exceptions of the module level: one root, subclasses that carry their context."""

from __future__ import annotations


class ModuleError(Exception):
    """Root of every error raised by the ``modules`` package."""


class ProfileError(ModuleError, ValueError):
    """A module profile is physically or geometrically invalid.

    Attributes:
        field: Dotted path of the offending profile field, e.g. ``bellows.effective_area_m2``.
        value: The offending value.
        reason: What is wrong and what was expected.
    """

    def __init__(self, field: str, value: object, reason: str) -> None:
        self.field = field
        self.value = value
        self.reason = reason
        super().__init__(f"invalid module profile field '{field}' = {value!r}: {reason}")


class InvalidInputError(ModuleError, ValueError):
    """A numeric input (pressures, tilts, wrenches) is NaN, infinite or has the wrong shape.

    Attributes:
        field: Name of the offending argument, e.g. ``pressures_bar``.
        reason: What is wrong.
    """

    def __init__(self, field: str, reason: str) -> None:
        self.field = field
        self.reason = reason
        super().__init__(f"invalid '{field}': {reason}")


class UnknownProfileError(ModuleError, KeyError):
    """A module profile name is not registered; lists the available ones."""

    def __init__(self, name: str, available: tuple[str, ...]) -> None:
        self.name = name
        self.available = available
        super().__init__(f"unknown module profile '{name}'; available: {', '.join(available)}")

    def __str__(self) -> str:  # KeyError would quote the message
        return self.args[0]


class DataFileError(ModuleError, ValueError):
    """A data file (point cloud, reference table) is missing or malformed.

    :class:`pneutrunk.cascade.errors.InputFileError` derives from it for the cascade level's files.

    Attributes:
        file: Path of the file (or the option, e.g. ``--columns``).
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
