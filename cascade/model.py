"""The built chain: URDF, Pinocchio model and per-module feed-forward models from a config.

DESIGN 4.1: YAML -> :class:`~pneutrunk.cascade.config.ChainConfig` -> URDF
(:func:`pneutrunk.modules.physics.multibody.chain_urdf`) -> Pinocchio model
(:class:`pneutrunk.modules.physics.multibody.ChainModel` built from that URDF text). Each module
also gets its feed-forward model (shipped default, a JSON file, or calibrated from the twin) and its
*calibrated tilt range*: the model's validity box intersected with the profile's mechanical
stops and the config's optional narrower limits, and its *tilt region* (a model of format
version 2: the measured tilt polygon of each ``P_agr`` level), inside which the resolver keeps
the module's targets.

Example::

    from pneutrunk.cascade.config import default_config
    from pneutrunk.cascade.model import build_chain

    chain = build_chain(default_config())
    tip = chain.frame_id("tip")
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pneutrunk.cascade.config import FF_DEFAULT, FF_TWIN, ChainConfig
from pneutrunk.cascade.errors import CascadeError
from pneutrunk.modules.calibration.feedforward import FeedForwardModel, load_default_model
from pneutrunk.modules.calibration.validity import TiltRegion
from pneutrunk.modules.physics.multibody import ChainModel, Payload, chain_urdf
from pneutrunk.modules.profile.parameters import ModuleProfile, get_profile


class FrameNotFoundError(CascadeError, KeyError):
    """A frame name is not in the chain model; lists the valid ones.

    Attributes:
        name: The requested frame.
        available: The model's frame names.
    """

    def __init__(self, name: str, available: tuple[str, ...]) -> None:
        self.name = name
        self.available = available
        super().__init__(f"frame '{name}' not in the chain model; available: "
                         f"{', '.join(available)}")

    def __str__(self) -> str:  # KeyError would quote the message
        return self.args[0]


class FeedForwardUnavailableError(CascadeError):
    """A module asks for a feed-forward model this installation cannot produce."""


@dataclass(frozen=True)
class BuiltChain:
    """A chain built from its configuration.

    Attributes:
        config: The configuration it was built from.
        profiles: Module profiles, base to tip.
        feedforward: Feed-forward model of every module.
        urdf: URDF text of the chain.
        model: Pinocchio model wrapper (tilt <-> configuration conversion, FK).
        tilt_limits_rad: Calibrated tilt range ``(N, 2, 2)``: module, axis (x, y),
            (min, max) [rad].
        p_agr_range_bar: ``P_agr`` range of each module's model ``(N, 2)`` [bar].
        stiffness_bar: Preferred ``P_agr`` of each module ``(N,)`` [bar].
        tilt_regions: Each module's validity region (the measured tilt polygon per
            ``P_agr`` level, :mod:`pneutrunk.modules.calibration.validity`), ``None`` for a
            model with a box validity only; targets stay inside it.
    """

    config: ChainConfig
    profiles: tuple[ModuleProfile, ...]
    feedforward: tuple[FeedForwardModel, ...]
    urdf: str
    model: ChainModel
    tilt_limits_rad: np.ndarray
    p_agr_range_bar: np.ndarray
    stiffness_bar: np.ndarray
    tilt_regions: tuple[TiltRegion | None, ...] = ()

    @property
    def module_count(self) -> int:
        """Number of modules."""
        return len(self.profiles)

    @property
    def frame_names(self) -> tuple[str, ...]:
        """Names of every frame of the Pinocchio model."""
        return tuple(f.name for f in self.model.model.frames)

    def frame_id(self, name: str) -> int:
        """Pinocchio frame index of ``name``.

        Raises:
            FrameNotFoundError: If there is no such frame (the message lists the valid ones).
        """
        if not self.model.model.existFrame(name):
            raise FrameNotFoundError(name, self.frame_names)
        return int(self.model.model.getFrameId(name))


def config_urdf(config: ChainConfig) -> str:
    """URDF text of the chain a configuration describes (deterministic)."""
    profiles = [get_profile(m.profile) for m in config.modules]
    return chain_urdf(profiles, name=config.name, tool_offset_m=config.tool_offset_m,
                      payload=_payload(config))


def _payload(config: ChainConfig) -> Payload:
    return Payload(mass_kg=config.payload.mass_kg, offset_m=config.payload.offset_m)


def _twin_model(profile: ModuleProfile, cache_dir: Path | None) -> FeedForwardModel:
    try:
        from pneutrunk.modules.calibration.regression import calibrate_twin_model
    except ImportError as exc:
        raise FeedForwardUnavailableError(
            "feedforward 'twin' needs pneutrunk.modules.calibration.regression."
            f"calibrate_twin_model, which this installation does not provide ({exc}); "
            "use 'default' or a model file") from None
    return calibrate_twin_model(profile, step_bar=0.2, cache_dir=cache_dir)


def default_cache_dir() -> Path:
    """Where ``twin`` calibrations are cached by default.

    ``$XDG_CACHE_HOME/pneutrunk-cascade/feedforward`` (``~/.cache`` when unset).
    """
    root = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(root) / "pneutrunk-cascade" / "feedforward"


def _load_models(config: ChainConfig,
                 profiles: list[ModuleProfile]) -> tuple[FeedForwardModel, ...]:
    cache: dict[tuple[str, str], FeedForwardModel] = {}
    cache_dir = default_cache_dir()
    if config.calibration_cache_dir is not None:
        base = Path(config.source).resolve().parent if config.source else Path.cwd()
        cache_dir = base / config.calibration_cache_dir
    out = []
    for module, profile in zip(config.modules, profiles, strict=True):
        key = (module.feedforward, profile.name)
        if key not in cache:
            if module.feedforward == FF_DEFAULT:
                cache[key] = load_default_model(profile.name)
            elif module.feedforward == FF_TWIN:
                cache[key] = _twin_model(profile, cache_dir)
            else:
                cache[key] = FeedForwardModel.load(module.feedforward)
        out.append(cache[key])
    return tuple(out)


def _intersect(*ranges: tuple[float, float] | None) -> tuple[float, float]:
    valid = [r for r in ranges if r is not None]
    return max(r[0] for r in valid), min(r[1] for r in valid)


def build_chain(config: ChainConfig) -> BuiltChain:
    """Build the URDF, the Pinocchio model and the feed-forward models of a configuration.

    Raises:
        CascadeError: If a module's calibrated tilt range is empty, or ``twin`` models
            cannot be produced.
        pneutrunk.modules.calibration.feedforward.FeedForwardFileError: If a model file
            is malformed.
    """
    profiles = [get_profile(m.profile) for m in config.modules]
    models = _load_models(config, profiles)
    urdf = config_urdf(config)
    chain_model = ChainModel(profiles, tool_offset_m=config.tool_offset_m,
                             payload=_payload(config), urdf=urdf)
    n = len(profiles)
    limits = np.empty((n, 2, 2))
    p_range = np.empty((n, 2))
    regions: list[TiltRegion | None] = []
    for k, (module, profile, ff) in enumerate(zip(config.modules, profiles, models,
                                                  strict=True)):
        v = ff.validity
        for axis, (mech, calib, user) in enumerate((
                (profile.tilt_limits_x_deg, v.tilt_x_range_deg, module.tilt_limits_x_deg),
                (profile.tilt_limits_y_deg, v.tilt_y_range_deg, module.tilt_limits_y_deg))):
            lo, hi = _intersect(mech, calib, user)
            if not lo < hi:
                raise CascadeError(f"module {k + 1}: empty tilt range on axis "
                                   f"{'xy'[axis]} (mechanical {mech}, calibrated {calib}, "
                                   f"configured {user}) [deg]")
            limits[k, axis] = np.radians([lo, hi])
        p_range[k] = v.p_agr_range_bar
        regions.append(None if v.region is None
                       else v.region.within_box(np.degrees(limits[k])))
    stiffness = np.array([m.stiffness_bar for m in config.modules])
    return BuiltChain(config=config, profiles=tuple(profiles), feedforward=models, urdf=urdf,
                 model=chain_model, tilt_limits_rad=limits, p_agr_range_bar=p_range,
                 stiffness_bar=stiffness,
                 tilt_regions=tuple(regions))
