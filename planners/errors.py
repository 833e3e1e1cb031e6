"""Exceptions of the planning level: one root, subclasses that carry their context."""

from __future__ import annotations

from pneutrunk.cascade.errors import ConfigError


class PlannerError(Exception):
    """Root of every error raised by the ``planners`` package."""


class PathError(PlannerError, ValueError):
    """A path cannot be built (a bad duration, a degenerate arc, an empty waypoint list)."""


class PathFileError(PlannerError, ConfigError):
    """A path YAML file is invalid: a :class:`~pneutrunk.cascade.errors.ConfigError` of a path.

    Same attributes and ``file:line: field: reason`` message as the chain YAML's errors
    (file, line, field, e.g. ``path[3].blend_mm``, reason).
    """


class TimingError(PlannerError):
    """The time scaling failed (``ruckig`` found no profile for a segment)."""
