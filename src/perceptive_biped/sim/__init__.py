"""Batched physics: N Cassie simulations stepped per policy step in MuJoCo's C threads."""

from perceptive_biped.sim.batched import BatchedPhysics, PhysicsBackend, StepReport, default_num_threads

__all__ = ["BatchedPhysics", "PhysicsBackend", "StepReport", "default_num_threads"]
