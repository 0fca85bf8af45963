"""From the paper's unit-less PhysX stiffnesses to a continuum material (docs/physics.md).

A stiffness `s` in (0, 1] maps to a Young's modulus through a compliance
`1 / E(s) = 1 / young_max + (1 - s) / (s young_soft)`: stiffness 1 is `young_max`, 0.8 is
about 4.5 times softer (PhysX's "fraction of the error corrected per iteration" makes 0.8
markedly softer than 1), 0.3 is jelly. `stretching_stiffness` sets the shear modulus and
`volume_stiffness` the bulk modulus, each from its own `E(s)` and the Poisson ratio, so at
equal stiffnesses the body is an isotropic material of modulus `E(s)` and ratio `poisson`.
"""

from __future__ import annotations

import jax.numpy as jnp

from softjax.physics.types import SimConfig

__all__ = ["moduli", "young_modulus"]


def young_modulus(stiffness, config: SimConfig):
    """Young's modulus (Pa) for a unit-less PhysX stiffness in (0, 1]."""
    s = jnp.clip(stiffness, 1e-4, 1.0)
    return 1.0 / (1.0 / config.young_max + (1.0 - s) / (s * config.young_soft))


def moduli(stretching_stiffness, volume_stiffness, config: SimConfig):
    """`(shear, bulk)` moduli (Pa): `mu = E(s_stretch) / (2 (1 + nu))`,
    `K = E(s_volume) / (3 (1 - 2 nu))`."""
    nu = config.poisson
    mu = young_modulus(stretching_stiffness, config) / (2.0 * (1.0 + nu))
    bulk = young_modulus(volume_stiffness, config) / (3.0 * (1.0 - 2.0 * nu))
    return mu, bulk
