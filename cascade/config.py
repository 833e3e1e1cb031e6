"""YAML chain configuration: strict, frozen pydantic v2 models and a line-aware loader.

A chain file describes the modules (a count, or an explicit list), each module's profile,
feed-forward model, stiffness and adapter, the loop rates, the resolver's weights and limits,
the tool offset and an optional payload. Degrees appear only here and on the CLI; every
name carries its unit. Example (``examples/chain_3.yaml``)::

    name: pneutrunk_3
    module_count: 3
    module_defaults: {profile: pneutrunk, feedforward: default, stiffness_bar: 9.0}
    rates: {task_rate_hz: 50, control_rate_hz: 100, physics_rate_hz: 1000}
    tool_offset_m: [0.0, 0.0, 0.05]

Feed-forward model per module: ``default`` (the model shipped for the profile), ``twin``
(calibrated from the digital twin and cached, see :mod:`pneutrunk.cascade.model`), or a JSON model
file whose path is relative to the YAML file.

:func:`load_config` raises :class:`pneutrunk.cascade.errors.ConfigError` naming ``file:line``, the
field path (``modules[2].stiffness_bar``) and what was expected.
"""

from __future__ import annotations

import difflib
import math
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

from pneutrunk.cascade.errors import ConfigError
from pneutrunk.modules.hardware.opcua import BR_PV_NAMESPACE_URI, OpcUaNodeMap
from pneutrunk.modules.profile.parameters import available_profiles

FF_DEFAULT = "default"
FF_TWIN = "twin"

_STRICT = ConfigDict(strict=True, extra="forbid", frozen=True)
Vec3 = Annotated[tuple[float, float, float], Field(strict=False)]
Range = Annotated[tuple[float, float], Field(strict=False)]


# -- hardware adapters ------------------------------------------------------------------------
Port = Annotated[int, Field(ge=1, le=65535)]


def _existing_file(value: str | None, info: ValidationInfo, what: str) -> str | None:
    """``value`` resolved against the YAML file's folder; it must exist."""
    if value is None:
        return None
    base = (info.context or {}).get("base_dir", Path.cwd())
    path = Path(value) if Path(value).is_absolute() else Path(base) / value
    if not path.is_file():
        raise ValueError(f"{what} file '{value}' does not exist (looked for {path})")
    return str(path.resolve())


class SimAdapterConfig(BaseModel):
    """The simulated twin (``adapter: sim`` or ``adapter: {kind: sim}``)."""

    model_config = _STRICT

    kind: Literal["sim"] = "sim"


class OpcUaSecurityConfig(BaseModel):
    """Security of an OPC UA link.

    Attributes:
        policy: ``Basic256Sha256``, or ``none`` (no signing or encryption; warns).
        mode: ``SignAndEncrypt`` or ``Sign``.
        certificate: The client's application certificate (relative to the YAML file).
        private_key: Its private key (PEM).
        server_certificate: The server certificate to trust (default: the one the server
            presents in its endpoint list).
        username: User name; without one the certificate is the user identity.
        password_env: Environment variable holding the password (passwords are never in
            the YAML).
    """

    model_config = _STRICT

    policy: Literal["Basic256Sha256", "none"]
    mode: Literal["SignAndEncrypt", "Sign"] = "SignAndEncrypt"
    certificate: str | None = None
    private_key: str | None = None
    server_certificate: str | None = None
    username: str | None = Field(default=None, min_length=1)
    password_env: str | None = Field(default=None, pattern=r"^[A-Za-z_][A-Za-z0-9_]*$")

    @field_validator("certificate", "private_key", "server_certificate")
    @classmethod
    def _file_exists(cls, value: str | None, info: ValidationInfo) -> str | None:
        return _existing_file(value, info, info.field_name.replace("_", " "))

    @model_validator(mode="after")
    def _complete(self) -> OpcUaSecurityConfig:
        if self.policy != "none" and (self.certificate is None or self.private_key is None):
            raise ValueError(f"policy {self.policy} needs 'certificate' and 'private_key' "
                             "(the client's application certificate and key)")
        if (self.username is None) != (self.password_env is None):
            raise ValueError("give both 'username' and 'password_env', or neither")
        return self


class OpcUaNodesConfig(BaseModel):
    """Node id templates of the PLC's variables (``{module}``, ``{bellows}``, ``{channel}``).

    Attributes:
        pressure_cmd_bar: Setpoint of a bellows [bar] (written).
        pressure_bar: Readback of a bellows [bar].
        tilt_x_deg: ``alpha_x`` of a module [deg].
        tilt_y_deg: ``alpha_y`` of a module [deg].
        status: PLC status word (subscribed; ``null``: none).
        alarm: PLC alarm text (subscribed; ``null``: none).
        layout: ``arrays``: exchange the PLC arrays the four cyclic templates are elements of
            (``::AsGlobalPV:pressure_bar[{channel}]`` is element ``channel`` of
            ``::AsGlobalPV:pressure_bar``; 3 nodes read, 1 written per cycle); ``elements``:
            one node per value.
    """

    model_config = _STRICT

    pressure_cmd_bar: str = OpcUaNodeMap.pressure_cmd_bar
    pressure_bar: str = OpcUaNodeMap.pressure_bar
    tilt_x_deg: str = OpcUaNodeMap.tilt_x_deg
    tilt_y_deg: str = OpcUaNodeMap.tilt_y_deg
    status: str | None = OpcUaNodeMap.status
    alarm: str | None = OpcUaNodeMap.alarm
    layout: Literal["arrays", "elements"] = OpcUaNodeMap.layout

    @field_validator("*")
    @classmethod
    def _template(cls, value: str | None) -> str | None:
        if value is not None:
            try:
                value.format(module=0, bellows=0, channel=0)
            except (KeyError, IndexError, ValueError) as exc:
                raise ValueError(f"node id template '{value}' may use only {{module}}, "
                                 f"{{bellows}} and {{channel}} ({exc})") from None
        return value

    @model_validator(mode="after")
    def _layout_fits(self) -> OpcUaNodesConfig:
        OpcUaNodeMap(**self.model_dump())   # its ValueError names the template that does not
        return self


class OpcUaAdapterConfig(BaseModel):
    """A module on a PLC over OPC UA.

    Attributes:
        kind: ``opcua``.
        endpoint: Server URL (``opc.tcp://host:port``).
        security: ``none`` (spelled out) or the security settings; required.
        namespace_uri: Namespace of the node ids (index looked up at connect).
        nodes: Node id templates.
        slot: The module's slot on the PLC (default: its place in the chain).
        slot_count: Module slots the PLC serves.
        request_timeout_s: Longest wait for one Read or Write [s].
        connect_timeout_s: Longest wait for connecting [s].
        prefetch_read: Send each cycle's Read right after the previous Write (readings up
            to one control period older, no round trip inside the cycle).
    """

    model_config = _STRICT

    kind: Literal["opcua"]
    endpoint: str = Field(pattern=r"^opc\.tcp://[^\s/:]+(:\d+)?(/.*)?$")
    security: OpcUaSecurityConfig | Literal["none"]
    namespace_uri: str = Field(default=BR_PV_NAMESPACE_URI, min_length=1)
    nodes: OpcUaNodesConfig = OpcUaNodesConfig()
    slot: int | None = Field(default=None, ge=0)
    slot_count: int = Field(default=7, ge=1, le=200)
    request_timeout_s: float = Field(default=0.05, gt=0.0, le=10.0)
    connect_timeout_s: float = Field(default=15.0, gt=0.0, le=120.0)
    prefetch_read: bool = True


class UdpAdapterConfig(BaseModel):
    """A module on the PneuTrunk lab's UDP text link.

    Attributes:
        kind: ``udp``.
        plc_address: The PLC's address.
        plc_port: PLC port receiving setpoints.
        plc_reading_port: PLC port sending readings (and receiving the replies).
        pc_address: Local address to bind.
        pc_port: Local port receiving readings.
        scale_per_bar: PLC units per bar of a setpoint (required: the PLC program's choice).
        plc_max_value: The PLC's clamp [PLC units] (default: 5 bar).
        slot: The module's slot in the datagrams (default: its place in the chain).
        slot_count: Slots per datagram (7 on the lab's PLC).
        stale_after_s: A reading older than this is no answer [s].
        connect_timeout_s: Longest wait for the first reading [s].
    """

    model_config = _STRICT

    kind: Literal["udp"]
    plc_address: str = Field(min_length=1)
    plc_port: Port = 12050
    plc_reading_port: Port = 12051
    pc_address: str = "0.0.0.0"
    pc_port: Port = 12050
    scale_per_bar: float = Field(gt=0.0)
    plc_max_value: int | None = Field(default=None, ge=1)
    slot: int | None = Field(default=None, ge=0)
    slot_count: int = Field(default=7, ge=1, le=200)
    stale_after_s: float = Field(default=0.015, gt=0.0)
    connect_timeout_s: float = Field(default=3.0, gt=0.0, le=120.0)


def _adapter_kind(value: Any) -> Any:
    """The old spelling ``adapter: sim`` is ``{kind: sim}``."""
    return {"kind": value} if isinstance(value, str) else value


AdapterConfig = Annotated[SimAdapterConfig | OpcUaAdapterConfig | UdpAdapterConfig,
                          Field(discriminator="kind"), BeforeValidator(_adapter_kind)]


class ModuleConfig(BaseModel):
    """One module of the chain.

    Attributes:
        profile: Registered module profile name
            (``pneutrunk.modules.profile.parameters.available_profiles``).
        feedforward: ``"default"``, ``"twin"`` or a model file relative to the YAML file
            (stored resolved to an absolute path after validation).
        stiffness_bar: Preferred aggregate pressure ``P_agr`` [bar].
        adapter: Hardware adapter: ``sim`` (the simulated twin), ``{kind: opcua, ...}`` or
            ``{kind: udp, ...}`` (:class:`OpcUaAdapterConfig`, :class:`UdpAdapterConfig`).
        tilt_limits_x_deg: Optional narrower ``alpha_x`` range (min, max) [deg].
        tilt_limits_y_deg: Optional narrower ``alpha_y`` range (min, max) [deg].
    """

    model_config = _STRICT

    profile: str = "pneutrunk"
    feedforward: str = FF_DEFAULT
    stiffness_bar: float = Field(default=9.0, gt=0.0, le=15.0)
    adapter: AdapterConfig = SimAdapterConfig()
    tilt_limits_x_deg: Range | None = None
    tilt_limits_y_deg: Range | None = None

    @field_validator("profile")
    @classmethod
    def _known_profile(cls, value: str) -> str:
        if value not in available_profiles():
            raise ValueError(f"unknown module profile '{value}'; expected one of "
                             f"{', '.join(available_profiles())}")
        return value

    @field_validator("feedforward")
    @classmethod
    def _model_file_exists(cls, value: str, info: ValidationInfo) -> str:
        if value in (FF_DEFAULT, FF_TWIN):
            return value
        base = (info.context or {}).get("base_dir", Path.cwd())
        path = Path(value) if Path(value).is_absolute() else Path(base) / value
        if not path.is_file():
            raise ValueError(f"feed-forward model file '{value}' does not exist (looked for "
                             f"{path}); expected 'default', 'twin' or an existing JSON file")
        return str(path.resolve())

    @field_validator("tilt_limits_x_deg", "tilt_limits_y_deg")
    @classmethod
    def _ordered_range(cls, value: tuple[float, float] | None) -> tuple[float, float] | None:
        if value is not None and not (math.isfinite(value[0]) and math.isfinite(value[1])
                                      and value[0] < 0.0 < value[1]):
            raise ValueError("expected (min, max) in degrees with min < 0 < max")
        return value


class ModuleDefaults(ModuleConfig):
    """Values every module of ``module_count`` (or every list entry) starts from."""


class RatesConfig(BaseModel):
    """Loop rates.

    Attributes:
        task_rate_hz: Resolver (task-space) rate [Hz].
        control_rate_hz: Per-module FFvI controller rate [Hz].
        physics_rate_hz: Twin integration rate [Hz] (an integer multiple of the control rate).
    """

    model_config = _STRICT

    task_rate_hz: float = Field(default=50.0, gt=0.0)
    control_rate_hz: float = Field(default=100.0, gt=0.0)
    physics_rate_hz: float = Field(default=1000.0, gt=0.0, le=100_000.0)

    @model_validator(mode="after")
    def _ordered(self) -> RatesConfig:
        if not self.task_rate_hz <= self.control_rate_hz <= self.physics_rate_hz:
            raise ValueError("expected task_rate_hz <= control_rate_hz <= physics_rate_hz")
        ratio = self.physics_rate_hz / self.control_rate_hz
        if abs(ratio - round(ratio)) > 1e-9:
            raise ValueError("physics_rate_hz must be an integer multiple of control_rate_hz")
        return self


class ResolverWeights(BaseModel):
    """Cost weights of the resolver QP (DESIGN 4.3).

    The tilt block of the QP is ``J^T W^2 J + (mu + r d + w_post^2) I`` with ``d`` the
    largest diagonal entry of ``J^T W^2 J``; the stiffness block is ``c d I``.

    Attributes:
        position_per_m: Weight of the tip position error [1/m].
        orientation_per_rad: Weight of the orientation / pointing error [1/rad].
        damping: Initial Levenberg-Marquardt damping ``mu`` relative to ``d`` [1]; adapted
            from the gain ratio of every step.
        regularisation: Constant Tikhonov term ``r`` on the tilt step, relative to ``d`` [1].
        posture_per_rad: Pull of the tilts towards zero (redundancy resolution) [1/rad].
        stiffness_step: Cost ``c`` of a ``P_agr`` step relative to ``d`` [1/bar^2]. The
            preference for each module's requested stiffness is not traded against the
            goal: after every step each ``P_agr`` moves towards its request as far as the
            bellows band and the load rule allow. Keep it small: a goal that needs a module
            softer than requested (its bellows band binds at the requested P_agr) otherwise
            stalls short of the tolerance (1e-3 left a corner goal at 0.06 mm).
    """

    model_config = _STRICT

    position_per_m: float = Field(default=1.0, gt=0.0)
    orientation_per_rad: float = Field(default=0.2, ge=0.0)
    damping: float = Field(default=1e-3, ge=0.0)
    regularisation: float = Field(default=1e-7, gt=0.0, lt=1.0)
    posture_per_rad: float = Field(default=1e-5, ge=0.0)
    stiffness_step: float = Field(default=1e-6, gt=0.0)


class ResolverLimits(BaseModel):
    """Step bounds, safety margins and the load rule of the resolver.

    Attributes:
        max_step_tilt_deg: Bound of one iteration's tilt change per joint [deg].
        max_step_stiffness_bar: Bound of one iteration's ``P_agr`` change [bar].
        pressure_min_bar: Lowest allowed bellows pressure [bar].
        pressure_max_bar: Highest allowed bellows pressure [bar] (at most the regulator's
            working maximum).
        max_gravity_sag_deg: Largest static sag gravity may cause on a module at its
            ``P_agr``: sets the load-dependent minimum ``P_agr`` [deg].
    """

    model_config = _STRICT

    max_step_tilt_deg: float = Field(default=6.0, gt=0.0, le=45.0)
    max_step_stiffness_bar: float = Field(default=3.0, gt=0.0)
    pressure_min_bar: float = Field(default=0.0, ge=0.0)
    pressure_max_bar: float = Field(default=5.0, gt=0.0)
    max_gravity_sag_deg: float = Field(default=2.0, gt=0.0)

    @model_validator(mode="after")
    def _pressure_band(self) -> ResolverLimits:
        if not self.pressure_min_bar < self.pressure_max_bar:
            raise ValueError("expected pressure_min_bar < pressure_max_bar")
        return self


class ResolverConfig(BaseModel):
    """Resolver settings.

    Attributes:
        weights: Cost weights.
        limits: Step bounds and limits.
        position_tolerance_mm: Converged when the position error is below this [mm].
        orientation_tolerance_deg: ... and the orientation error below this [deg].
        max_iterations: Iteration cap per goal (all restarts together).
        restarts: Restarts from another start when the iteration stalls short of the goal
            (a local minimum, typically near a singular configuration of the chain).
        restart_below_mm: Only restart when the stalled position residual is below this
            [mm]; farther goals are taken as unreachable at once.
        restart_below_deg: ... and the orientation residual below this [deg].
        restart_spread: Restart points cycle through a uniform draw from this fraction of
            every tilt range, one from the whole range and a corner of the range
            (deterministically: the same goal gives the same result) [1].
    """

    model_config = _STRICT

    weights: ResolverWeights = ResolverWeights()
    limits: ResolverLimits = ResolverLimits()
    position_tolerance_mm: float = Field(default=0.01, gt=0.0)
    orientation_tolerance_deg: float = Field(default=0.005, gt=0.0)
    max_iterations: int = Field(default=300, ge=1, le=10_000)
    restarts: int = Field(default=30, ge=0, le=100)
    restart_below_mm: float = Field(default=5.0, gt=0.0)
    restart_below_deg: float = Field(default=2.0, gt=0.0)
    restart_spread: float = Field(default=0.5, gt=0.0, le=1.0)


class PayloadConfig(BaseModel):
    """A point mass on the tool frame.

    Attributes:
        mass_kg: Mass [kg].
        offset_m: Centre of mass in the tool frame [m].
    """

    model_config = _STRICT

    mass_kg: float = Field(ge=0.0, le=100.0)
    offset_m: Vec3 = (0.0, 0.0, 0.0)


class ViewerConfig(BaseModel):
    """MeshCat options.

    Attributes:
        enabled: Open a MeshCat viewer when running.
        trail: Draw the tip's trail.
        trail_length: Number of trail points kept.
    """

    model_config = _STRICT

    enabled: bool = False
    trail: bool = True
    trail_length: int = Field(default=500, ge=1)


class ChainConfig(BaseModel):
    """A validated chain configuration.

    Exactly one of ``module_count`` (every module takes ``module_defaults``) or ``modules``
    (explicit list, each entry overriding ``module_defaults``) is given; after validation
    :attr:`modules` always holds the full list.

    Attributes:
        name: Robot name (URDF).
        module_count: Number of identical modules (>= 1).
        adapter: The adapter of every module that names none (``None``: ``sim``); a
            module's own or ``module_defaults``' adapter takes precedence.
        module_defaults: Per-module values applied before each entry's own.
        modules: The modules, base to tip.
        rates: Loop rates.
        resolver: Resolver settings.
        tool_offset_m: Tool frame ``tip`` in the last top plate [m].
        payload: Tip payload.
        viewer: MeshCat options.
        fault_policy: What every module does when any module faults, within the same
            control cycle: ``hold_all`` (every module holds its last applied command),
            ``vent_all`` (every module vents), ``vent_faulted`` (the faulted module vents,
            the others hold); the run then ends
            (:mod:`pneutrunk.cascade.runtime.fault_policy`).
        overrun_fault_cycles: Consecutive control cycles longer than the control period
            that latch an overrun fault on every module (``K``; hardware adapters only:
            the twin waits for the loop, so there an overrun is counted, not a fault).
        calibration_cache_dir: Where ``twin`` calibrations are cached (relative to the YAML
            file); ``None`` uses :func:`pneutrunk.cascade.model.default_cache_dir`.
        source: The YAML file this came from (``None`` for built-in configs).
    """

    model_config = _STRICT

    name: str = Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_\-]+$")
    module_count: int | None = Field(default=None, ge=1, le=200)
    adapter: AdapterConfig | None = None
    module_defaults: ModuleDefaults = ModuleDefaults()
    modules: tuple[ModuleConfig, ...] = Field(default=(), strict=False)
    rates: RatesConfig = RatesConfig()
    resolver: ResolverConfig = ResolverConfig()
    tool_offset_m: Vec3 = (0.0, 0.0, 0.0)
    payload: PayloadConfig = PayloadConfig(mass_kg=0.0)
    viewer: ViewerConfig = ViewerConfig()
    fault_policy: Literal["hold_all", "vent_all", "vent_faulted"] = "hold_all"
    overrun_fault_cycles: int = Field(default=10, ge=1, le=10_000)
    calibration_cache_dir: str | None = None
    source: str | None = None

    @model_validator(mode="before")
    @classmethod
    def _expand_modules(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data
        has_count = data.get("module_count") is not None
        has_list = "modules" in data
        if has_count == has_list:
            raise ValueError("expected exactly one of 'module_count' (an integer >= 1) or "
                             "'modules' (a list of module entries)")
        defaults = data.get("module_defaults", {})
        if not isinstance(defaults, dict):
            return data  # the field validator reports the wrong type
        if data.get("adapter") is not None and "adapter" not in defaults:
            defaults = {**defaults, "adapter": data["adapter"]}
        out = dict(data)
        if has_count:
            count = data["module_count"]
            if isinstance(count, int) and not isinstance(count, bool) and 1 <= count <= 200:
                out["modules"] = [dict(defaults) for _ in range(count)]
        elif isinstance(data["modules"], list):
            if not data["modules"]:
                raise ValueError("'modules' must list at least one module")
            out["modules"] = [{**defaults, **m} if isinstance(m, dict) else m
                              for m in data["modules"]]
        return out

    @property
    def module_total(self) -> int:
        """Number of modules of the chain."""
        return len(self.modules)


DEFAULT_CONFIG_NAME = "default"


def default_config() -> ChainConfig:
    """The built-in chain: three ``pneutrunk`` modules with their shipped feed-forward model."""
    return ChainConfig(name="pneutrunk_3", module_count=3)


def config_from_argument(value: str | Path) -> ChainConfig:
    """The config a CLI argument names: a YAML path, or ``default`` for the built-in one.

    Raises:
        ConfigError: As :func:`load_config`.
    """
    if str(value) == DEFAULT_CONFIG_NAME:
        return default_config()
    return load_config(value)


# -- loading ----------------------------------------------------------------------------------


def _to_python(node: yaml.Node, path: tuple, lines: dict[tuple, int]) -> Any:
    """Plain Python data from a composed YAML node, recording the line of every path."""
    lines[path] = node.start_mark.line + 1
    if isinstance(node, yaml.MappingNode):
        out: dict = {}
        for key_node, value_node in node.value:
            key = yaml.safe_load(yaml.serialize(key_node)) if key_node.tag != \
                "tag:yaml.org,2002:str" else key_node.value
            if key in out:
                raise ConfigError("", key_node.start_mark.line + 1, _dotted(path + (key,)),
                                  "duplicate key")
            out[key] = _to_python(value_node, path + (key,), lines)
            lines[path + (key,)] = key_node.start_mark.line + 1
        return out
    if isinstance(node, yaml.SequenceNode):
        return [_to_python(v, path + (i,), lines) for i, v in enumerate(node.value)]
    return yaml.safe_load(yaml.serialize(node))


def _dotted(loc: tuple) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


def _line_of(loc: tuple, lines: dict[tuple, int]) -> int | None:
    for cut in range(len(loc), -1, -1):
        if loc[:cut] in lines:
            return lines[loc[:cut]]
    return None


def _describe(error: dict) -> str:
    kind = error["type"]
    if kind == "missing":
        return "required field is missing"
    if kind == "extra_forbidden":
        return "unknown field"
    msg = error["msg"].removeprefix("Value error, ")
    given = error.get("input")
    if kind.endswith("_type") or kind.endswith("_parsing"):
        return f"{msg} (got {type(given).__name__} {given!r})"
    if isinstance(given, (int, float, str)) and not isinstance(given, bool):
        return f"{msg} (got {given!r})"
    return msg


def _clean_loc(loc: tuple) -> tuple:
    # pydantic inserts union member names (e.g. 'int') into locations; drop those.
    # The adapter union's tags ('opcua', ...), its members and validators name no field.
    return tuple(p for p in loc if not (isinstance(p, str) and (
        p in ("int", "float", "str", "none", "tuple", "sim", "opcua", "udp",
              "OpcUaSecurityConfig") or p.startswith(("function-", "literal[")))))


def _check_top_level_keys(data: dict, source: str, lines: dict[tuple, int]) -> None:
    """Name an unknown top-level key on its own line.

    Runs before the module-count check, which would otherwise report a misspelt
    ``module_count`` as missing, on line 1.
    """
    known = sorted(set(ChainConfig.model_fields) - {"source"})
    for key in data:
        if key not in known:
            close = difflib.get_close_matches(str(key), known, n=1)
            hint = f"; did you mean '{close[0]}'?" if close else \
                f"; expected one of {', '.join(known)}"
            raise ConfigError(source, lines[(key,)], str(key), f"unknown field{hint}")


def parse_config(text: str, source: str = "<string>",
                 base_dir: Path | None = None) -> ChainConfig:
    """Validate YAML text as a chain configuration.

    Args:
        text: YAML document.
        source: Name used in error messages (the file path).
        base_dir: Directory relative model files are resolved against (default: cwd).

    Raises:
        ConfigError: On YAML syntax errors and on every validation failure, with
            ``file:line``, the field path and what was expected.
    """
    data, lines = yaml_mapping(text, source, "chain settings")
    _check_top_level_keys(data, source, lines)
    has_count, has_list = "module_count" in data, "modules" in data
    if has_count == has_list:
        where = lines.get(("modules",), lines.get(("module_count",), lines[()]))
        raise ConfigError(source, where, "modules" if has_list else "module_count",
                          "expected exactly one of 'module_count' (an integer >= 1) or "
                          "'modules' (a list of module entries)")
    data["source"] = source
    context = {"base_dir": base_dir if base_dir is not None else Path.cwd()}
    try:
        return ChainConfig.model_validate(data, context=context)
    except ValidationError as exc:
        raise validation_error(exc, source, lines) from None


def yaml_mapping(text: str, source: str, what: str) -> tuple[dict, dict[tuple, int]]:
    """Plain data of a YAML mapping and the line of every field path in it.

    Shared by every strict YAML file of the project (chain configs, planned paths).

    Args:
        text: YAML document.
        source: Name used in error messages (the file path).
        what: What the mapping holds, for the messages (e.g. ``chain settings``).

    Returns:
        The data and a map from field path (a tuple of keys and indices) to its 1-based line.

    Raises:
        ConfigError: On YAML syntax errors, duplicate keys, an empty file or a document
            that is not a mapping.
    """
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark
        raise ConfigError(source, mark.line + 1 if mark else None, "",
                          f"invalid YAML: {exc.problem}") from None
    if node is None:
        raise ConfigError(source, 1, "", f"empty file; expected a mapping of {what}")
    lines: dict[tuple, int] = {}
    try:
        data = _to_python(node, (), lines)
    except ConfigError as exc:
        raise ConfigError(source, exc.line, exc.field, exc.reason) from None
    if not isinstance(data, dict):
        raise ConfigError(source, lines[()], "", f"expected a mapping of {what}")
    return data, lines


def validation_error(exc: ValidationError, source: str,
                     lines: dict[tuple, int]) -> ConfigError:
    """The :class:`ConfigError` of pydantic's first error: ``file:line``, field path, reason.

    Args:
        exc: The validation error.
        source: The file, as given.
        lines: Line of every field path (from :func:`yaml_mapping`).
    """
    first = exc.errors()[0]
    loc = _clean_loc(first["loc"])
    return ConfigError(source, _line_of(loc, lines), _dotted(loc), _describe(first))


def load_config(path: str | Path) -> ChainConfig:
    """Read and validate a chain configuration file.

    Args:
        path: The YAML file.

    Returns:
        The validated configuration; relative model paths resolve against the file's folder.

    Raises:
        ConfigError: If the file does not exist, is not valid YAML, or fails validation
            (the message names ``file:line``, the field path and what was expected).
    """
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise ConfigError(str(path), None, "", f"cannot read config: {exc.strerror}") from None
    return parse_config(text, str(path), p.resolve().parent)
