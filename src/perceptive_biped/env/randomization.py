"""Domain randomisation of damping, masses (with inertia) and friction, drawn per reset."""

from __future__ import annotations

import dataclasses

import numpy as np

from perceptive_biped.env.config import DomainRandomizationConfig


@dataclasses.dataclass
class RandomizedParameters:
    """Per-env model fields and the factors that produced them (for the privileged observation)."""

    fields: dict[str, np.ndarray]
    damping_factor: np.ndarray
    mass_factor: np.ndarray
    friction_factor: np.ndarray


def sample_parameters(
    rng: np.random.Generator,
    count: int,
    nominal: dict[str, np.ndarray],
    config: DomainRandomizationConfig,
    pelvis_body: int | None = None,
) -> RandomizedParameters:
    """Draw randomised model fields for ``count`` envs from the nominal ones.

    * ``dof_damping`` [N·m·s/rad]: each DOF × U(damping_scale);
    * ``body_mass`` [kg] and ``body_inertia`` [kg·m²]: each body × U(mass_scale), the
      inertia by the same factor (a uniformly denser body);
    * ``geom_friction``: every geom's coefficients × one U(friction_scale) per env.

    ``config.pelvis_mass_scale`` maps body ``pelvis_body``'s uniform draw onto its own range
    (the other draws are unchanged). With randomisation disabled the factors are 1 and the
    fields nominal.
    """
    ndof, nbody = nominal["dof_damping"].shape[0], nominal["body_mass"].shape[0]
    if config.pelvis_mass_scale is not None and not (pelvis_body is not None and 0 <= pelvis_body < nbody):
        raise ValueError(f"pelvis_mass_scale needs the pelvis body index in [0, {nbody}), got pelvis_body={pelvis_body!r}")
    if config.enabled:
        damping = rng.uniform(*config.damping_scale, size=(count, ndof))
        # low + (high - low) * u, as rng.uniform computes it, so the default draws stay bit-identical
        mass_low = np.full(nbody, config.mass_scale[0])
        mass_high = np.full(nbody, config.mass_scale[1])
        if config.pelvis_mass_scale is not None:
            mass_low[pelvis_body], mass_high[pelvis_body] = config.pelvis_mass_scale
        mass = mass_low + (mass_high - mass_low) * rng.random(size=(count, nbody))
        friction = rng.uniform(*config.friction_scale, size=(count,))
    else:
        damping, mass, friction = np.ones((count, ndof)), np.ones((count, nbody)), np.ones(count)
    fields = {
        "dof_damping": nominal["dof_damping"] * damping,
        "body_mass": nominal["body_mass"] * mass,
        "body_inertia": nominal["body_inertia"] * mass[:, :, None],
        "geom_friction": nominal["geom_friction"] * friction[:, None, None],
    }
    return RandomizedParameters(fields, damping, mass, friction)
