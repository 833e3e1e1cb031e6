"""Cascade level: chain config, Pinocchio model, OSQP resolver, chain runtime, MeshCat, CLI."""
