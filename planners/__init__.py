"""Planning level: trajectories in task and joint space, time scaling, stiffness ramps.

- :mod:`~pneutrunk.planners.path`: :class:`~pneutrunk.planners.path.MinimumJerkPath`, the
  straight SE3 path to one goal timed by the minimum-jerk profile (the runtime's default
  task reference for ``Chain.move_to``);
- :mod:`~pneutrunk.planners.errors`: :class:`~pneutrunk.planners.errors.PlannerError`, the
  root of this package's errors.

This level may import ``cascade`` and ``modules``; neither imports it (the runtime loads its
default path planner by name).
"""
