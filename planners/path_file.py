"""Path YAML files: strict, line-aware, in millimetres and degrees.

A path file lists what the tip does after an optional point-to-point ``start``; every
position is relative to the chain's tip when the path is planned (``origin: start``, the
default) or in the world (``origin: world``). Example (``examples/paths/circle_30mm.yaml``)::

    name: circle_30mm
    limits: {speed_mm_s: 10}
    start: {position_mm: [15, 0, -3]}
    path:
      - arc: {center_mm: [0, 0, -3], angle_deg: 360}

Items of ``path``:

- a waypoint: ``position_mm`` and at most one of ``rpy_deg`` (a pose: fixed-axis roll,
  pitch, yaw of the tool) or ``axis`` (where the tool's ``tool_axis`` points); optional
  ``stiffness_bar`` (one value for every module, or one per module), ``duration_s`` (the
  time to get there; the longer of it and the fastest the limits allow) and ``blend_mm``
  (round the corner here with an arc of that radius instead of stopping);
- an arc: ``arc: {center_mm, angle_deg, normal}`` (``normal`` default ``[0, 0, 1]``; positive
  angles turn counter-clockwise about it) with optional ``stiffness_bar`` and ``duration_s``.

``limits`` (all optional): ``speed_mm_s`` (20), ``acceleration_mm_s2`` (50),
``jerk_mm_s3`` (500), ``tilt_rate_deg_s`` (15), ``p_agr_rise_bar_s`` and
``p_agr_fall_bar_s`` (default: from the bellows regulators). Path-wide:
``minimum_duration_s``, ``tolerance_mm`` (0.1), ``tolerance_deg`` (0.1), ``frame`` (``tip``).

:func:`load_path` raises :class:`~pneutrunk.planners.errors.PathFileError` as
``file:line: field: reason``, with the helpers of the chain YAML
(:func:`pneutrunk.cascade.config.yaml_mapping`, :func:`~pneutrunk.cascade.config.validation_error`).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import pinocchio as pin
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from pneutrunk.cascade.config import validation_error, yaml_mapping
from pneutrunk.cascade.errors import ConfigError
from pneutrunk.planners.errors import PathError, PathFileError
from pneutrunk.planners.limits import MotionLimits
from pneutrunk.planners.waypoints import ArcMove, PathSpec, Waypoint

_STRICT = ConfigDict(strict=True, extra="forbid", frozen=True)
Vec3 = Annotated[tuple[float, float, float], Field(strict=False)]
Positive = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
Stiffness = Positive | Annotated[tuple[Positive, ...], Field(strict=False, min_length=1)]


class LimitsFile(BaseModel):
    """``limits`` of a path file (mm, degrees, bar, seconds)."""

    model_config = _STRICT

    speed_mm_s: Positive = 20.0
    acceleration_mm_s2: Positive = 50.0
    jerk_mm_s3: Positive = 500.0
    tilt_rate_deg_s: Positive = 15.0
    p_agr_rise_bar_s: Positive | None = None
    p_agr_fall_bar_s: Positive | None = None

    def to_limits(self) -> MotionLimits:
        """The SI limits."""
        return MotionLimits(self.speed_mm_s * 1e-3, self.acceleration_mm_s2 * 1e-3,
                            self.jerk_mm_s3 * 1e-3, math.radians(self.tilt_rate_deg_s),
                            self.p_agr_rise_bar_s, self.p_agr_fall_bar_s)


def _stiffness(value: float | tuple[float, ...] | None) -> tuple[float, ...] | None:
    if value is None:
        return None
    values = (value,) if isinstance(value, float | int) else tuple(value)
    if not values or not all(math.isfinite(v) and v > 0.0 for v in values):
        raise ValueError("expected positive values [bar]: one for every module, or one each")
    return tuple(float(v) for v in values)


class WaypointFile(BaseModel):
    """A waypoint of a path file."""

    model_config = _STRICT

    position_mm: Vec3
    rpy_deg: Vec3 | None = None
    axis: Vec3 | None = None
    tool_axis: Vec3 = (0.0, 0.0, 1.0)
    stiffness_bar: Stiffness | None = None
    duration_s: Positive | None = None
    blend_mm: Annotated[float, Field(ge=0.0, allow_inf_nan=False)] = 0.0

    @model_validator(mode="after")
    def _one_orientation(self) -> WaypointFile:
        if self.rpy_deg is not None and self.axis is not None:
            raise ValueError("give at most one of rpy_deg (a pose) and axis (a pointing axis)")
        for name in ("position_mm", "rpy_deg", "axis", "tool_axis"):
            value = getattr(self, name)
            if value is not None and not all(math.isfinite(v) for v in value):
                raise ValueError(f"{name} must be finite numbers")
        for name in ("axis", "tool_axis"):
            value = getattr(self, name)
            if value is not None and float(np.linalg.norm(value)) < 1e-9:
                raise ValueError(f"{name} must be a non-zero direction")
        _stiffness(self.stiffness_bar)
        return self

    def to_waypoint(self, line: int | None) -> Waypoint:
        """The planner's waypoint (SI units)."""
        position = tuple(v * 1e-3 for v in self.position_mm)
        common = {"stiffness_bar": _stiffness(self.stiffness_bar),
                  "duration_s": self.duration_s, "blend_m": self.blend_mm * 1e-3,
                  "tool_axis": tuple(self.tool_axis), "line": line}
        if self.rpy_deg is not None:
            rotation = pin.rpy.rpyToMatrix(*np.radians(self.rpy_deg))
            return Waypoint(position, "pose", rotation=rotation, **common)
        if self.axis is not None:
            return Waypoint(position, "axis", axis=tuple(self.axis), **common)
        return Waypoint(position, **common)


class ArcFields(BaseModel):
    """The ``arc`` mapping of an arc item."""

    model_config = _STRICT

    center_mm: Vec3
    angle_deg: Annotated[float, Field(allow_inf_nan=False)]
    normal: Vec3 = (0.0, 0.0, 1.0)

    @model_validator(mode="after")
    def _valid(self) -> ArcFields:
        if self.angle_deg == 0.0:
            raise ValueError("angle_deg must not be zero")
        if float(np.linalg.norm(self.normal)) < 1e-9:
            raise ValueError("normal must be a non-zero direction")
        return self


class ArcFile(BaseModel):
    """An arc item of a path file."""

    model_config = _STRICT

    arc: ArcFields
    stiffness_bar: Stiffness | None = None
    duration_s: Positive | None = None

    @model_validator(mode="after")
    def _valid(self) -> ArcFile:
        _stiffness(self.stiffness_bar)
        return self

    def to_arc(self, line: int | None) -> ArcMove:
        """The planner's arc (SI units)."""
        return ArcMove(tuple(v * 1e-3 for v in self.arc.center_mm),
                       math.radians(self.arc.angle_deg), tuple(self.arc.normal),
                       _stiffness(self.stiffness_bar), self.duration_s, line)


class PathFile(BaseModel):
    """A whole path file."""

    model_config = _STRICT

    name: str = Field(default="path", min_length=1, max_length=64,
                      pattern=r"^[A-Za-z0-9_\-]+$")
    origin: Literal["start", "world"] = "start"
    frame: str = Field(default="tip", min_length=1)
    limits: LimitsFile = LimitsFile()
    minimum_duration_s: Positive | None = None
    tolerance_mm: Positive = 0.1
    tolerance_deg: Positive = 0.1
    start: WaypointFile | None = None
    path: tuple[WaypointFile | ArcFile, ...] = Field(strict=False, min_length=1)


def _item_model(data: dict) -> type[BaseModel]:
    return ArcFile if isinstance(data, dict) and "arc" in data else WaypointFile


def parse_path(text: str, source: str = "<string>") -> PathSpec:
    """Validate YAML text as a path.

    Raises:
        PathFileError: On YAML syntax errors and every validation failure, as
            ``file:line: field: reason``.
    """
    try:
        data, lines = yaml_mapping(text, source, "path settings")
        items = data.get("path")
        if isinstance(items, list):   # validate each item as the kind it says it is
            for i, item in enumerate(items):
                model = _item_model(item)
                try:
                    model.model_validate(item)
                except ValidationError as exc:
                    located = validation_error(exc, source, {k[2:]: v for k, v in lines.items()
                                                             if k[:2] == ("path", i)})
                    raise ConfigError(source, located.line, f"path[{i}]"
                                      + (f".{located.field}" if located.field else ""),
                                      located.reason) from None
        try:
            parsed = PathFile.model_validate(data)
        except ValidationError as exc:
            raise validation_error(exc, source, lines) from None
    except ConfigError as exc:
        raise PathFileError(exc.file, exc.line, exc.field, exc.reason) from None
    out: list[Waypoint | ArcMove] = []
    for i, item in enumerate(parsed.path):
        line = lines.get(("path", i))
        out.append(item.to_arc(line) if isinstance(item, ArcFile) else item.to_waypoint(line))
    start = parsed.start.to_waypoint(lines.get(("start",))) if parsed.start else None
    try:
        return PathSpec(tuple(out), start, parsed.limits.to_limits(), parsed.origin,
                        parsed.frame, parsed.minimum_duration_s, parsed.tolerance_mm,
                        parsed.tolerance_deg, parsed.name, source)
    except PathError as exc:
        raise PathFileError(source, lines.get(("limits",)), "limits", str(exc)) from None


def load_path(path: str | Path) -> PathSpec:
    """Read and validate a path file.

    Raises:
        PathFileError: If the file cannot be read or is invalid (``file:line: field: reason``).
    """
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise PathFileError(str(path), None, "", f"cannot read the path file: "
                                                  f"{exc.strerror}") from None
    return parse_path(text, str(path))


__all__ = ["ArcFile", "LimitsFile", "PathFile", "WaypointFile", "load_path", "parse_path"]
