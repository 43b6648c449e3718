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
    """(count,) effective foot–terrain slide friction over its nominal value (the draw itself
    with ``per_env`` friction; with ``per_geom`` the mean over both feet of MuJoCo's max rule)."""


def sample_parameters(
    rng: np.random.Generator,
    count: int,
    nominal: dict[str, np.ndarray],
    config: DomainRandomizationConfig,
    pelvis_body: int | None = None,
    contact_geoms: tuple[int, tuple[int, ...]] | None = None,
) -> RandomizedParameters:
    """Draw randomised model fields for ``count`` envs from the nominal ones.

    * ``dof_damping`` [N·m·s/rad]: each DOF × U(damping_scale);
    * ``body_mass`` [kg] and ``body_inertia`` [kg·m²]: each body × U(mass_scale), the
      inertia by the same factor (a uniformly denser body);
    * ``geom_friction``: with ``friction_draw="per_env"`` every geom's coefficients × one
      U(friction_scale) per env; with ``per_geom`` every coefficient of every geom × its own
      draw (the reference code's randomisation).

    ``config.pelvis_mass_scale`` maps body ``pelvis_body``'s uniform draw onto its own range
    (the other draws are unchanged). ``contact_geoms`` = (terrain geom, foot geoms) is needed for
    ``per_geom`` friction, to report the effective foot–terrain factor. With randomisation
    disabled the factors are 1 and the fields nominal.
    """
    ndof, nbody = nominal["dof_damping"].shape[0], nominal["body_mass"].shape[0]
    if config.pelvis_mass_scale is not None and not (pelvis_body is not None and 0 <= pelvis_body < nbody):
        raise ValueError(f"pelvis_mass_scale needs the pelvis body index in [0, {nbody}), got pelvis_body={pelvis_body!r}")
    per_geom = config.enabled and config.friction_draw == "per_geom"
    if per_geom and contact_geoms is None:
        raise ValueError("friction_draw='per_geom' needs contact_geoms=(terrain geom, foot geoms) to report the effective friction factor")
    if config.enabled:
        damping = rng.uniform(*config.damping_scale, size=(count, ndof))
        # low + (high - low) * u, as rng.uniform computes it, so the default draws stay bit-identical
        mass_low = np.full(nbody, config.mass_scale[0])
        mass_high = np.full(nbody, config.mass_scale[1])
        if config.pelvis_mass_scale is not None:
            mass_low[pelvis_body], mass_high[pelvis_body] = config.pelvis_mass_scale
        mass = mass_low + (mass_high - mass_low) * rng.random(size=(count, nbody))
        if per_geom:
            geom_factor = rng.uniform(*config.friction_scale, size=(count, *nominal["geom_friction"].shape))
        else:
            friction = rng.uniform(*config.friction_scale, size=(count,))
            geom_factor = friction[:, None, None]
    else:
        damping, mass, friction = np.ones((count, ndof)), np.ones((count, nbody)), np.ones(count)
        geom_factor = friction[:, None, None]
    geom_friction = nominal["geom_friction"] * geom_factor
    if per_geom:
        friction = effective_friction_factor(geom_friction, nominal["geom_friction"], *contact_geoms)
    fields = {
        "dof_damping": nominal["dof_damping"] * damping,
        "body_mass": nominal["body_mass"] * mass,
        "body_inertia": nominal["body_inertia"] * mass[:, :, None],
        "geom_friction": geom_friction,
    }
    return RandomizedParameters(fields, damping, mass, friction)


def effective_friction_factor(
    geom_friction: np.ndarray, nominal_friction: np.ndarray, terrain_geom: int, foot_geoms: tuple[int, ...]
) -> np.ndarray:
    """Mean over ``foot_geoms`` of the slide friction MuJoCo gives a contact of that foot geom
    with ``terrain_geom`` (the larger of the two geoms' coefficients), over the same for the
    nominal model: (count, ngeom, 3) coefficients → (count,) factors."""
    feet = list(foot_geoms)
    contact = np.maximum(geom_friction[:, feet, 0], geom_friction[:, terrain_geom, 0][:, None])
    nominal_contact = np.maximum(nominal_friction[feet, 0], nominal_friction[terrain_geom, 0])
    return (contact / nominal_contact).mean(axis=1)
