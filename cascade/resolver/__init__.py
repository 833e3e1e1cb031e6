"""The cascade resolver (DESIGN 4.3): an end-effector goal to per-module tilt and stiffness.

Where things live:

* :mod:`~pneutrunk.cascade.resolver.solver`: :class:`Resolver`, the iteration (linearise,
  solve the QP, check the step against the model, damp, restart);
* :mod:`~pneutrunk.cascade.resolver.qp`: the one OSQP problem of fixed sparsity, its value
  buffer and the compiled kernels that fill it;
* :mod:`~pneutrunk.cascade.resolver.feedforward`: every module's feed-forward model at once;
* :mod:`~pneutrunk.cascade.resolver.load`: the load-dependent minimum ``P_agr``;
* :mod:`~pneutrunk.cascade.resolver.damping`: Levenberg-Marquardt damping;
* :mod:`~pneutrunk.cascade.resolver.result`: what a solve returns;
* :mod:`~pneutrunk.cascade.resolver.limits`: checks of targets against every limit.
"""
