"""Exceptions of the planning level: one root, subclasses that carry their context."""

from __future__ import annotations


class PlannerError(Exception):
    """Root of every error raised by the ``planners`` package."""


class PathError(PlannerError, ValueError):
    """A path cannot be built (a bad duration, a degenerate arc, an empty waypoint list)."""


class PathFileError(PlannerError, ValueError):
    """A path YAML file is invalid.

    Attributes:
        file: Path of the file as given.
        line: 1-based line of the offending entry (``None`` when unknown).
        field: Dotted field path, e.g. ``path[3].blend_mm``.
        reason: What is wrong and what was expected.
    """

    def __init__(self, file: str, line: int | None, field: str, reason: str) -> None:
        self.file = file
        self.line = line
        self.field = field
        self.reason = reason
        where = f"{file}:{line}" if line is not None else file
        super().__init__(f"{where}: {field}: {reason}" if field else f"{where}: {reason}")


class TimingError(PlannerError):
    """The time scaling failed (``ruckig`` found no profile for a segment)."""
