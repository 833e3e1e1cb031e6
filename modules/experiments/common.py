"""What the experiments share: the controllers under test and a fresh loop per run."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from pneutrunk.modules.calibration.feedforward import FeedForwardModel, load_default_model
from pneutrunk.modules.control import FFvIController, PIDController, TiltController
from pneutrunk.modules.errors import InvalidInputError
from pneutrunk.modules.experiments.closed_loop import ClosedLoop, LoopConfig
from pneutrunk.modules.physics.multibody import Payload
from pneutrunk.modules.profile.parameters import PNEUTRUNK, ModuleProfile
from pneutrunk.modules.twin.module_twin import ModuleTwin

#: Controller configurations of the paper by name.
CONTROLLERS: tuple[str, ...] = ("ffvi", "pid", "ki350", "ki75", "ff")
LABELS: dict[str, str] = {"ffvi": "FFvI", "pid": "PID", "ki350": "FF+I K=350",
                          "ki75": "FF+I K=75", "ff": "FF only"}

#: ``progress(fraction)`` callback of one experiment.
Progress = Callable[[float], None]


@dataclass(frozen=True)
class Setup:
    """The module, its feed-forward model and the loop timing used by all experiments.

    Attributes:
        profile: The nominal module profile the controllers declare (their kinematics and
            pressure range).
        ff_model: Feed-forward model (default: the one shipped for the profile, loaded
            when the setup is made).
        loop: Loop timing.
        seed: Base seed of the sensor noise (each run derives its own).
        plant: Profile of the twin the controllers run on (``None``: ``profile``; a perturbed
            or identified plant keeps the controllers from knowing the plant, DESIGN 3.3a).
    """

    profile: ModuleProfile = PNEUTRUNK
    ff_model: FeedForwardModel | None = None
    loop: LoopConfig = field(default_factory=LoopConfig)
    seed: int = 1
    plant: ModuleProfile | None = None

    def __post_init__(self) -> None:
        if self.ff_model is None:
            # Resolved once here, so every run of an experiment uses the same model.
            object.__setattr__(self, "ff_model", load_default_model(self.profile.name))

    @property
    def plant_profile(self) -> ModuleProfile:
        """The profile the twin is built from."""
        return self.plant if self.plant is not None else self.profile

    def model(self) -> FeedForwardModel:
        """The feed-forward model in use."""
        return self.ff_model  # type: ignore[return-value]

    def controller(self, name: str, stiffness_bar: float) -> TiltController:
        """A fresh controller of one of :data:`CONTROLLERS`."""
        model, profile = self.model(), self.profile
        if name == "ffvi":
            return FFvIController(model, profile, stiffness_bar)
        if name == "pid":
            return PIDController(profile, stiffness_bar)
        if name == "ki350":
            return FFvIController.constant_gain(model, profile, 350.0, stiffness_bar)
        if name == "ki75":
            return FFvIController.constant_gain(model, profile, 75.0, stiffness_bar)
        if name == "ff":
            return FFvIController.feedforward_only(model, profile, stiffness_bar)
        raise InvalidInputError("controller", f"unknown '{name}'; valid: {', '.join(CONTROLLERS)}")

    def loop_for(self, controller: TiltController, run_index: int,
                 profile: ModuleProfile | None = None,
                 payload: Payload | None = None) -> ClosedLoop:
        """A closed loop on a fresh twin of the plant (at rest, zero pressure, zero tilt)."""
        twin = ModuleTwin(profile or self.plant_profile, seed=self.seed * 1000 + run_index,
                          payload=payload)
        return ClosedLoop(twin, controller, self.loop)


def scaled(progress: Progress | None, start: float, span: float) -> Progress | None:
    """A progress callback mapping ``[0, 1]`` of a sub-task onto ``[start, start + span]``."""
    if progress is None:
        return None
    return lambda fraction: progress(start + span * fraction)
