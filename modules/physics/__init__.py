"""Physics of a module: bellows (eq. 2-8), regulators, sensors, forces, dynamics, statics."""
