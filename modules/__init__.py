"""Module level: one bellows tilt module (geometry, physics, twin, calibration, control).

Where things live (each subpackage one concept; imports point down this list only, checked by
``lint-imports``):

- :mod:`~pneutrunk.modules.experiments`: the paper's experiments (DESIGN 3.7) and their
  closed-loop harness;
- :mod:`~pneutrunk.modules.hardware`: the adapter lifecycle of one module (configure, activate,
  read, write, deactivate, error), the safety layer around every adapter, the ``sim`` adapter;
- :mod:`~pneutrunk.modules.control`: per-module tilt controllers (FFvI, eq. 11-14; the PID
  baseline), gain schedules, stiffness transitions;
- :mod:`~pneutrunk.modules.calibration`: point clouds, Algorithm 1, the two-step regression
  into the feed-forward model (eq. 9-10), the sweep, the accuracy report, the ANFIS baseline,
  and the shipped model (``data/``);
- :mod:`~pneutrunk.modules.twin`: the physical twin of one module and its report against the
  paper;
- :mod:`~pneutrunk.modules.physics`: bellows (eq. 2-8), regulators, sensors, bellows forces,
  chain dynamics on Pinocchio, statics, and the multibody model (URDF) of a chain;
- :mod:`~pneutrunk.modules.kinematics`: the closed-form bellows lengths of a module (eq. 1)
  and their Jacobian;
- :mod:`~pneutrunk.modules.profile`: the frozen description of a module and its YAML
  overrides; :mod:`~pneutrunk.modules.errors`: the level's exceptions (root
  :class:`~pneutrunk.modules.errors.ModuleError`).
"""
