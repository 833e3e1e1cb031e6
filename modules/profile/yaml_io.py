"""Read a module profile from a YAML file: a built-in base profile plus overrides.

Example file::

    base: pneutrunk          # optional, the default
    name: my_module
    base_radius_m: 0.1
    bellows:
      friction_force_n: 1.5
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import yaml

from pneutrunk.modules.errors import ProfileError
from pneutrunk.modules.profile.parameters import (
    BellowsParams,
    ModuleProfile,
    RegulatorParams,
    TiltSensorParams,
    get_profile,
)

_NESTED = {"bellows": BellowsParams, "regulator": RegulatorParams, "sensor": TiltSensorParams}


def _coerce(value: object, field_path: str, current: object) -> object:
    if isinstance(current, tuple):
        if not isinstance(value, list | tuple) or len(value) != len(current):
            raise ProfileError(field_path, value, f"expected a list of {len(current)} numbers")
        return tuple(type(c)(v) if isinstance(v, int | float) else v for c, v in
                     zip(current, value, strict=True))
    if isinstance(current, float) and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if isinstance(current, int | float) and not isinstance(value, int | float):
        raise ProfileError(field_path, value, "expected a number")
    return value


def _apply(obj: object, overrides: dict, prefix: str) -> object:
    names = {f.name for f in dataclasses.fields(obj)}  # type: ignore[arg-type]
    changes = {}
    for key, value in overrides.items():
        path = f"{prefix}{key}"
        if key not in names:
            raise ProfileError(path, value, f"unknown field; valid: {', '.join(sorted(names))}")
        current = getattr(obj, key)
        if key in _NESTED and prefix == "":
            if not isinstance(value, dict):
                raise ProfileError(path, value, "expected a mapping")
            changes[key] = _apply(current, value, f"{key}.")
        else:
            changes[key] = _coerce(value, path, current)
    return dataclasses.replace(obj, **changes)  # type: ignore[type-var]


def load_profile(path: str | Path) -> ModuleProfile:
    """Load a profile YAML file (a base profile plus field overrides).

    Raises:
        ProfileError: On an unknown or invalid field (the message names it), or an unreadable
            file.
    """
    p = Path(path)
    try:
        data = yaml.safe_load(p.read_text())
    except OSError as exc:
        raise ProfileError("<file>", str(p), f"cannot read: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise ProfileError("<file>", str(p), f"invalid YAML: {exc}") from None
    if not isinstance(data, dict):
        raise ProfileError("<file>", str(p), "expected a mapping of profile fields")
    base = get_profile(str(data.pop("base", "pneutrunk")))
    try:
        return _apply(base, data, "")  # type: ignore[return-value]
    except ProfileError as exc:
        raise ProfileError(f"{p}: {exc.field}", exc.value, exc.reason) from None
