"""Per-module tilt controllers: FFvI, its constant-gain and FF-only variants, the PID.

All share :class:`ControllerOutput` and the :class:`TiltController` interface
(``update``, ``set_stiffness``, ``reset``, ``stiffness_bar``).
"""

from pneutrunk.modules.control.base import ControllerOutput, TiltController
from pneutrunk.modules.control.ffvi import FFvIConfig, FFvIController
from pneutrunk.modules.control.gain_schedule import (
    ConstantGain,
    ExponentialGain,
    GainSchedule,
    LinearGain,
    LogarithmicGain,
    make_schedule,
)
from pneutrunk.modules.control.pid import PIDConfig, PIDController
from pneutrunk.modules.control.stiffness import StiffnessRamp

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
