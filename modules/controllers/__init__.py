"""Per-module tilt controllers: FFvI, its constant-gain and FF-only variants, the PID.

All share :class:`ControllerOutput` and the :class:`TiltController` interface
(``update``, ``set_stiffness``, ``reset``, ``stiffness_bar``).
"""

from modules.controllers.base import ControllerOutput, TiltController
from modules.controllers.ffvi import FFvIConfig, FFvIController
from modules.controllers.gain_schedule import (
    ConstantGain,
    ExponentialGain,
    GainSchedule,
    LinearGain,
    LogarithmicGain,
    make_schedule,
)
from modules.controllers.pid import PIDConfig, PIDController
from modules.controllers.stiffness import StiffnessRamp

__all__ = [
    "ConstantGain",
    "ControllerOutput",
    "ExponentialGain",
    "FFvIConfig",
    "FFvIController",
    "GainSchedule",
    "LinearGain",
    "LogarithmicGain",
    "PIDConfig",
    "PIDController",
    "StiffnessRamp",
    "TiltController",
    "make_schedule",
]
