"""Module profiles: the frozen, validated description of one bellows tilt module.

``parameters`` holds the dataclasses and the registry of built-in profiles, ``yaml_io``
reads a profile from YAML (a built-in base plus overrides).
"""

from pneutrunk.modules.profile.parameters import (
    PNEUTRUNK,
    BellowsParams,
    ModuleProfile,
    RegulatorParams,
    TiltSensorParams,
    available_profiles,
    get_profile,
)

__all__ = [
    "PNEUTRUNK",
    "BellowsParams",
    "ModuleProfile",
    "RegulatorParams",
    "TiltSensorParams",
    "available_profiles",
    "get_profile",
]
