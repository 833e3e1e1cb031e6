"""Exceptions of the planning level."""

from __future__ import annotations


class PlannerError(Exception):
    """Root of every error raised by the ``planners`` package."""
