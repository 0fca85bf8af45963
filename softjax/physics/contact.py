"""Position constraints that are not material: the ground (contact with Coulomb friction)
and the hanging-node ties of grown bodies."""

from __future__ import annotations

import jax.numpy as jnp

from softjax.physics.types import Model

__all__ = ["ground_contact", "project_ties", "safe_div", "tie_offsets"]


def safe_div(num, den):
    return num / jnp.where(den > 0, den, 1.0) * (den > 0)


def tie_offsets(model: Model, x):
    """Each hanging node's offset from the midpoint of its edge at positions `x`, `[N, 3, P]`
    (`project_ties`'s `offset`)."""
    ties = model.mesh.ties
    return x[ties[:, 0]] - 0.5 * (x[ties[:, 1]] + x[ties[:, 2]])


def project_ties(model: Model, x, offset=0.0):
    """Hold each hanging node at the midpoint of its edge (a hard constraint, Jacobi). `x`
    are positions, or displacements from positions whose ties are off by `offset`
    (`tie_offsets`)."""
    ties, w = model.mesh.ties, model.inv_mass
    h, a, b = ties[:, 0], ties[:, 1], ties[:, 2]
    c = offset + (x[h] - 0.5 * (x[a] + x[b]))  # [N, 3, P]
    denom = w[h] + 0.25 * (w[a] + w[b])
    s = jnp.where(model.mesh.tie_mask, safe_div(1.0, denom), 0.0)
    s = s / jnp.max(model.tie_count[ties], axis=-1)
    corr = s[:, None, None] * c
    col = lambda i: w[i][:, None, None]
    return (x.at[h].add(-col(h) * corr).at[a].add(0.5 * col(a) * corr)
            .at[b].add(0.5 * col(b) * corr))


def ground_contact(model: Model, x, x_start, friction, height=0.0):
    """Push vertices out of the ground (z = 0) and apply positional Coulomb friction
    (Macklin et al. 2019): a contact's tangential motion within this substep is cancelled
    while it is below `mu_s * depth` (static), else reduced by `mu_k * depth` (kinetic);
    the depth is the normal correction, so the friction impulse is `mu` times the normal one.

    `x` and `x_start` (this substep's start) are positions, or displacements from positions
    `height` up (`[V, P]`, the heights where the frame began: the solver's `step`)."""
    z = height + x[:, 2]  # [V, P]
    depth = jnp.maximum(-z, 0.0)
    contact = (depth > 0) & (model.inv_mass > 0)[:, None]
    dxt = x[:, :2] - x_start[:, :2]  # [V, 2, P]
    dist = jnp.sqrt(jnp.sum(dxt * dxt, 1) + 1e-24)
    mu_k = friction[None]
    mu_s = mu_k * model.config.static_friction_scale
    static = dist < mu_s * depth
    scale = jnp.where(static, 1.0, jnp.minimum(mu_k * depth / dist, 1.0))
    xy = x[:, :2] - jnp.where(contact, scale, 0.0)[:, None] * dxt
    # a vertex out of the ground keeps its own displacement (not `z - height`, which rounds)
    lifted = jnp.where(z < 0.0, -height, x[:, 2])
    return jnp.concatenate([xy, lifted[:, None]], axis=1)
