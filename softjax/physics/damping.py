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

from softjax.physics import bodies
from softjax.physics.constraints import cross, dot3, edge_cofactors, stored
from softjax.physics.types import Model

__all__ = ["damp_deformation", "strain_rate_decay", "viscous_weights"]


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
    `exp(-rate dt)` (`rate` `[P]`, 1/s); per body of a disjoint mesh when `segments > 1`
    (in equal blocks here, packed in `_damp_packed`)."""
    if model.vertex_body is not None:
        return _damp_packed(model, x, v, rate, dt)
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


def _damp_packed(model: Model, x, v, rate, dt):
    """`damp_deformation` for packed bodies (`physics.bodies`): the same sums, per body
    through each vertex's body id."""
    total_of, spread = (lambda a: bodies.vertex_sum(model, a)), (
        lambda a: bodies.to_vertices(model, a))
    m = model.mass[:, None, None]  # [V, 1, 1]
    total = jnp.maximum(total_of(m), 1e-30)  # [S, 1, 1]
    xc = total_of(m * x) / total  # [S, 3, P]
    vc = total_of(m * v) / total
    r = x - spread(xc)
    momentum = total_of(m * cross(r, v - spread(vc)))  # [S, 3, P]
    rr = total_of(jnp.sum(m * r * r, 1))  # [S, P]
    outer = total_of(m[..., None, :] * r[:, :, None, :] * r[:, None, :, :])  # [S, 3, 3, P]
    inertia = rr[:, None, None] * jnp.eye(3, dtype=x.dtype)[None, :, :, None] - outer
    spin = _solve3(inertia, momentum)  # [S, 3, P]
    rigid = spread(vc) + cross(spread(spin), r)
    keep = jnp.exp(-rate * dt)  # [P]
    damped = rigid + (v - rigid) * keep
    return jnp.where((model.inv_mass > 0)[:, None, None], damped, v)


def viscous_weights(model: Model, h):
    """Each tet's corner mass times the fraction `1 - exp(-h nu / V0^(2/3))` of its strain
    rate that a substep of length `h` takes out, `[T, 1]` (0 for padded tets): the part of
    `strain_rate_decay` that does not change within a frame."""
    v0 = jnp.abs(model.rest_volume)[:, None]  # [T, 1]
    gamma = 1.0 - jnp.exp(-h * model.config.viscosity / jnp.cbrt(jnp.maximum(v0, 1e-30)) ** 2)
    return jnp.where(model.mesh.tet_mask[:, None], gamma * v0 / 4.0, 0.0) * model.config.density


def strain_rate_decay(model: Model, x, v, weights):
    """Velocities `[V, 3, P]` at the end of a substep with each tet's strain rate decayed: a
    viscosity of the material (`config.viscosity`, kinematic, m²/s); `weights` are
    `viscous_weights(model, h)` for the substep length `h`.

    In each tet the velocity gradient `L = D_v D_s^-1` (edges `D_s` of the positions `x`)
    has a symmetric part `S`, the strain rate; it is taken out of the tet's corners by a
    fraction `1 - exp(-h nu / V0^(2/3))`, a tet of size `l` losing its strain rate at
    `nu / l^2` per second, which is Kelvin-Voigt's rate `eta k^2 / rho` for a mode `l` long
    (`eta = rho nu`). The changes are averaged into each vertex by mass, so linear momentum is
    kept, a rigid motion (`S = 0`) and a body at rest are untouched, and the step is stable
    for any `h`. Tets flattened below 5 % of their rest volume are left out."""
    t = model.mesh.tets
    p = x[t]  # [T, 4, 3, P]
    e = p[:, 1:] - p[:, :1]  # [T, k, i, P] current edges
    u = v[t]
    du = u[:, 1:] - u[:, :1]  # [T, k, i, P] the edges' velocities
    c = edge_cofactors(e)
    det = dot3(e[:, 0], c[:, 0])  # [T, P] = 6 V
    ok = det > 0.3 * jnp.abs(model.rest_volume)[:, None]  # 6 V > 0.05 * 6 V0
    # L_ij = sum_k du_k,i (D_s^-1)_k,j, the rows of D_s^-1 being c_k / det
    # stored once (`constraints.stored`), not formed again in each of the corners' twelve
    # components (docs/performance.md)
    inv_det, w = stored(1.0 / jnp.where(ok, det, 1.0), jnp.where(ok, weights, 0.0))
    grad = jnp.sum(du[:, :, :, None] * c[:, :, None, :], 1) * inv_det[:, None, None]  # [T, i, j, P]
    sym = 0.5 * (grad + jnp.swapaxes(grad, 1, 2))
    r = p - jnp.mean(p, 1, keepdims=True)  # [T, 4, 3, P]
    # S r_a, [T, 4, 3, P], summed over j by slices (docs/performance.md)
    corner = sum(sym[:, None, :, j] * r[:, :, None, j] for j in range(3))
    impulse = jnp.zeros_like(v).at[t].add(-w[:, None, None] * corner)
    return v + impulse * model.inv_mass[:, None, None]
