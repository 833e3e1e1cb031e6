"""Planning level: task-space paths in time, with stiffness alongside, checked before motion.

- :mod:`~pneutrunk.planners.segments`: lines and arcs of the tip with the orientation
  geodesic, the pointing-axis slerp and the stiffness along them;
- :mod:`~pneutrunk.planners.waypoints`: a path as written (waypoints, arcs, an approach) and
  its segments, corners blended by tangent arcs;
- :mod:`~pneutrunk.planners.limits`: tip speed, acceleration, jerk, tilt rate and the
  ``P_agr`` rates of the bellows regulators;
- :mod:`~pneutrunk.planners.timing`: ruckig's time-optimal jerk-limited timing and
  :class:`~pneutrunk.planners.timing.TimedPath`, the timed reference the runtime follows;
- :mod:`~pneutrunk.planners.plan`: :func:`~pneutrunk.planners.plan.plan`, limits through the
  Jacobian and every task-period sample resolved before anything moves;
- :mod:`~pneutrunk.planners.path_file`: the strict path YAML;
- :mod:`~pneutrunk.planners.tracking`: the tip's lag, streaming to ``command_pose``;
- :mod:`~pneutrunk.planners.path`: :class:`~pneutrunk.planners.path.MinimumJerkPath`, the
  straight SE3 path to one goal (the runtime's default reference for ``Chain.move_to``);
- :mod:`~pneutrunk.planners.errors`: :class:`~pneutrunk.planners.errors.PlannerError`, the
  root of this package's errors.

This level may import ``cascade`` and ``modules``; neither imports it (the runtime loads its
default path planner by name; the CLI is the application on top).
"""
