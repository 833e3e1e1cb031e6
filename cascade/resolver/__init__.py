"""The OSQP cascade resolver: end-effector goal -> per-module tilt and P_agr targets."""
