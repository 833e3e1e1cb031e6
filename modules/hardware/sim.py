"""The ``sim`` adapter: per-module views onto one shared chain twin.

:class:`SimulatedChain` owns ONE :class:`~pneutrunk.modules.physics.dynamics.ChainDynamics` for the
whole chain, so every module is coupled to the others through Pinocchio (the base modules carry
the gravity of the downstream chain). Each :class:`SimModuleAdapter` reads its module's tilts
through that module's :class:`~pneutrunk.modules.physics.sensors.TiltSensor` and its regulator
readbacks with the monitor noise, and writes its row of the chain's setpoints. The physics runs at
its own step (1 kHz by default) when :meth:`SimulatedChain.advance` is called, whatever the
control rate is.

I/O timing (:mod:`~pneutrunk.modules.hardware.output_latch`, the model every run loop shares): a
setpoint written in control cycle ``k`` reaches the twin's regulators at the start of cycle
``k + 1``, as the PLC's 10 ms task writes its outputs at the end of the cycle in which it read
the inputs. The exhaust of a faulted module (:meth:`SimModuleAdapter.on_error`) is the
hardware's own reaction and acts at once.

Faults can be injected per module (:class:`SimFaultInjection`) to test the safety layer
against the twin: a stuck or biased sensor, a lost link, a supply that cannot reach the
commanded pressure.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pneutrunk.modules.hardware.adapter import CommunicationError, ModuleAdapter, ModuleReading
from pneutrunk.modules.hardware.output_latch import OutputLatch
from pneutrunk.modules.physics.dynamics import ChainDynamics
from pneutrunk.modules.physics.multibody import ChainModel
from pneutrunk.modules.physics.sensors import TiltSensor


@dataclass(frozen=True)
class SimFaultInjection:
    """Faults to inject into one simulated module.

    Attributes:
        freeze_tilts: The tilt reading stays at its last value (a stuck potentiometer).
        tilt_bias_deg: Added to the tilt reading ``(x, y)`` [deg] (a slipped sensor).
        link_lost: Reads and writes raise :class:`CommunicationError` (a lost connection).
        supply_limit_bar: The bellows cannot exceed this pressure (a failing supply or
            a leaking bellows) [bar]; ``None`` for a healthy supply.
    """

    freeze_tilts: bool = False
    tilt_bias_deg: tuple[float, float] = (0.0, 0.0)
    link_lost: bool = False
    supply_limit_bar: float | None = None


class SimulatedChain:
    """The shared twin of a whole chain, with one sensor pair per module.

    Args:
        chain: Chain model.
        physics_dt_s: Physics step [s].
        seed: Seed of the sensor and readback noise (``None``: fresh entropy).
        initial_tilts_rad: Start tilts ``(N, 2)`` [rad] (zero by default).
        initial_pressures_bar: Start pressures ``(N, 3)`` [bar] (zero by default).
        control_period_s: Period of the task that writes the setpoints [s]; a write reaches
            the regulators at the start of the next period.

    Attributes:
        outputs: The setpoints written and applied (:class:`OutputLatch`, ``(N, 3)`` [bar]).
    """

    def __init__(self, chain: ChainModel, physics_dt_s: float = 1e-3, seed: int | None = 0,
                 initial_tilts_rad: np.ndarray | None = None,
                 initial_pressures_bar: np.ndarray | None = None,
                 control_period_s: float = 0.01) -> None:
        self.chain = chain
        self.dynamics = ChainDynamics(chain, dt_s=physics_dt_s)
        self.rng = np.random.default_rng(seed)
        self.sensors = tuple(TiltSensor(p.sensor, self.rng) for p in chain.profiles)
        n = chain.module_count
        self.injections = [SimFaultInjection() for _ in range(n)]
        self._frozen_rad: list[np.ndarray | None] = [None] * n
        self._pending_s = 0.0
        # Per-module constants of the read path (it runs every control cycle of every module).
        self._tilt_index = chain.tilt_q_index
        self._noise_bar = [p.regulator.readback_noise_bar for p in chain.profiles]
        self._bias: list[tuple[SimFaultInjection, np.ndarray] | None] = [None] * n
        self.dynamics.reset(initial_tilts_rad, initial_pressures_bar)
        self.outputs = OutputLatch(np.zeros((n, 3)) if initial_pressures_bar is None
                                   else np.asarray(initial_pressures_bar, dtype=float),
                                   control_period_s)

    @property
    def module_count(self) -> int:
        """Number of modules."""
        return self.chain.module_count

    @property
    def time_s(self) -> float:
        """Simulated time [s]."""
        return self.dynamics.time_s

    def adapters(self, prefix: str = "m") -> list[SimModuleAdapter]:
        """One adapter per module, base to tip, named ``m1``, ``m2``, ..."""
        return [SimModuleAdapter(self, k, f"{prefix}{k + 1}") for k in range(self.module_count)]

    def inject(self, module: int, injection: SimFaultInjection) -> None:
        """Inject faults into module ``module`` (0-based); a default instance clears them."""
        self.injections[module] = injection
        if not injection.freeze_tilts:
            self._frozen_rad[module] = None

    def advance(self, duration_s: float) -> int:
        """Run the physics for ``duration_s`` in whole physics steps; returns the steps run.

        Fractions of a step carry over to the next call, so any control rate keeps time.
        Setpoints written since the last cycle boundary reach the regulators at the physics
        step of the next boundary, wherever that falls in this advance.
        """
        self._pending_s += float(duration_s)
        dt = self.dynamics.dt_s
        steps = int(np.floor(self._pending_s / dt + 1e-9))
        if steps <= 0:
            return 0
        self._pending_s -= steps * dt
        remaining = steps
        while remaining > 0:
            self._apply_setpoints()
            until_due = self.outputs.steps_until_due(self.dynamics.time_s, dt)
            chunk = remaining if until_due is None or until_due <= 0 else min(remaining,
                                                                               until_due)
            self.dynamics.step(chunk)
            remaining -= chunk
        self._apply_setpoints()   # a boundary at the end of this advance is applied now
        return steps

    def _apply_setpoints(self) -> None:
        """Hand the twin the setpoints due now, capped by any injected supply limit."""
        setpoints = self.outputs.update(self.dynamics.time_s)
        limits = [inj.supply_limit_bar for inj in self.injections]
        if any(lim is not None for lim in limits):
            setpoints = setpoints.copy()
            for k, lim in enumerate(limits):
                if lim is not None:
                    setpoints[k] = np.minimum(setpoints[k], lim)
        self.dynamics.set_setpoints(setpoints)

    # -- the per-module adapters' access -----------------------------------------------------
    def read_module(self, k: int) -> ModuleReading:
        """Sensor tilts and noisy pressure readbacks of module ``k`` (0-based), faults applied.

        Raises:
            CommunicationError: If the module's link is injected as lost.
        """
        inj = self.injections[k]
        if inj.link_lost:
            raise CommunicationError(f"m{k + 1}", "simulated link lost")
        # This module's row of ``dynamics.tilts_rad`` without gathering every module's.
        true_deg = np.degrees(self.dynamics.q[self._tilt_index[k]])
        bias = self._bias[k]
        if bias is None or bias[0] is not inj:   # injections may be replaced directly
            bias = (inj, np.asarray(inj.tilt_bias_deg, dtype=float))
            self._bias[k] = bias
        measured = np.radians(self.sensors[k].measure_deg(true_deg) + bias[1])
        if inj.freeze_tilts:
            if self._frozen_rad[k] is None:
                self._frozen_rad[k] = measured
            measured = self._frozen_rad[k].copy()   # the reading must not alias the frozen one
        noise = self._noise_bar[k]
        pressures = self.dynamics.pressure_bar[k].copy()
        if noise > 0:
            pressures = pressures + self.rng.normal(0.0, noise, 3)
        return ModuleReading(self.dynamics.time_s, measured, pressures)

    def write_module(self, k: int, pressures_bar: np.ndarray) -> None:
        """Write module ``k``'s setpoints [bar]; they reach its regulators next cycle.

        Raises:
            CommunicationError: If the module's link is injected as lost.
        """
        if self.injections[k].link_lost:
            raise CommunicationError(f"m{k + 1}", "simulated link lost")
        self.outputs.write(self.dynamics.time_s, pressures_bar, row=k)


class SimModuleAdapter(ModuleAdapter):
    """One module of a :class:`SimulatedChain`.

    Args:
        sim: The shared chain twin.
        index: Module index, 0-based from the base.
        name: Adapter name.
    """

    def __init__(self, sim: SimulatedChain, index: int, name: str) -> None:
        super().__init__(name)
        if not 0 <= index < sim.module_count:
            raise IndexError(f"module index {index} outside 0..{sim.module_count - 1}")
        self.sim = sim
        self.index = index

    def now_s(self) -> float:
        """Simulated time [s]."""
        return self.sim.time_s

    @property
    def pressure_limit_bar(self) -> float:
        """The regulator's working maximum [bar]."""
        return self.sim.chain.profiles[self.index].regulator.working_max_bar

    def on_error(self, reason: str) -> None:
        """A faulted twin module exhausts its bellows at once (the hardware's own exhaust)."""
        self.sim.outputs.force(np.zeros(3), row=self.index)

    def on_read(self) -> ModuleReading:
        """Sensor tilts and readback pressures of this module."""
        return self.sim.read_module(self.index)

    def on_write(self, pressures_bar: np.ndarray) -> None:
        """Set this module's regulator setpoints."""
        self.sim.write_module(self.index, pressures_bar)
