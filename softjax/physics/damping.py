"""Damping: the velocity of each body's deformation decays, its rigid motion does not.

Once a frame, each body's velocity is split into the rigid motion that carries its linear
and angular momentum (`v_c + w x r`, mass-weighted about its centroid) and the rest, the
deformation; the deformation's velocity decays by `exp(-rate dt)` (after Müller et al. 2007,
*Position Based Dynamics*, section 3.5). This is exact for any `dt` (so independent of the
substeps), the same on any mesh of the same body (every deformation mode decays at the same
rate), and keeps linear and angular momentum exactly; it damps neither falling, sliding nor
turning. A viscosity acting through the tets cannot do this with a local solver: a
Gauss-Seidel or Jacobi pass hardly reaches the smooth modes of a stiff body (docs/physics.md,
"Damping", has the measurement).
"""

from __future__ import annotations

import jax.numpy as jnp

from softjax.physics.constraints import cross
from softjax.physics.types import Model


def _solve3(a, b):
    """`a^-1 b` for symmetric `a` `[..., 3, 3, P]` and `b` `[..., 3, P]` (cofactors)."""
    e = lambda i, j: a[..., i, j, :]
    c00 = e(1, 1) * e(2, 2) - e(1, 2) * e(2, 1)
    c01 = e(0, 2) * e(2, 1) - e(0, 1) * e(2, 2)
    c02 = e(0, 1) * e(1, 2) - e(0, 2) * e(1, 1)
    c11 = e(0, 0) * e(2, 2) - e(0, 2) * e(2, 0)
    c12 = e(0, 2) * e(1, 0) - e(0, 0) * e(1, 2)
    c22 = e(0, 0) * e(1, 1) - e(0, 1) * e(1, 0)
    det = e(0, 0) * c00 + e(0, 1) * (e(1, 2) * e(2, 0) - e(1, 0) * e(2, 2)) + e(0, 2) * (
        e(1, 0) * e(2, 1) - e(1, 1) * e(2, 0))
    inv = jnp.stack([jnp.stack([c00, c01, c02], -2), jnp.stack([c01, c11, c12], -2),
                     jnp.stack([c02, c12, c22], -2)], -3)
    ok = (jnp.abs(det) > 1e-30)[..., None, :]
    safe = jnp.where(ok, det[..., None, :], 1.0)
    return jnp.where(ok, jnp.sum(inv * b[..., None, :, :], -2) / safe, 0.0)


def damp_deformation(model: Model, x, v, rate, dt):
    """Velocities `[V, 3, P]` with each body's deformation velocity scaled by
    `exp(-rate dt)` (`rate` `[P]`, 1/s); per body of a disjoint mesh when `segments > 1`."""
    s = model.segments
    shape = x.shape
    m = model.mass.reshape(s, -1)[:, :, None, None]  # [S, Vs, 1, 1]
    xs, vs = x.reshape((s, -1) + shape[1:]), v.reshape((s, -1) + shape[1:])  # [S, Vs, 3, P]
    total = jnp.maximum(jnp.sum(m, 1), 1e-30)  # [S, 1, 1]
    xc = jnp.sum(m * xs, 1) / total  # [S, 3, P]
    vc = jnp.sum(m * vs, 1) / total
    r = xs - xc[:, None]
    momentum = jnp.sum(m * cross(r, vs - vc[:, None]), 1)  # [S, 3, P]
    rr = jnp.sum(m * r * r, (1, 2))  # [S, P]
    outer = jnp.sum(m[..., None, :] * r[:, :, :, None, :] * r[:, :, None, :, :], 1)  # [S,3,3,P]
    inertia = rr[:, None, None] * jnp.eye(3, dtype=x.dtype)[None, :, :, None] - outer
    spin = _solve3(inertia, momentum)  # [S, 3, P]
    rigid = vc[:, None] + cross(jnp.broadcast_to(spin[:, None], r.shape), r)
    keep = jnp.exp(-rate * dt)  # [P]
    damped = rigid + (vs - rigid) * keep
    moving = (model.inv_mass > 0).reshape(s, -1)[:, :, None, None]
    return jnp.where(moving, damped, vs).reshape(shape)
