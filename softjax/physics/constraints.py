"""The material's constraints: two per tet, from a compressible neo-Hookean energy.

For a tet with rest edges `d0_k`, current edges `d_k` (from vertex 0) and deformation
gradient `F = D_s D_m^-1`, `J = det F`, `Ibar = J^(-2/3) tr F^T F`:

* isochoric `C_D = sqrt(Ibar - 3)`, compliance `1 / (mu V0)`;
* volumetric `C_H = J - 1`, compliance `1 / (K V0)`.

Their energies sum to `V0 psi`, `psi = mu/2 (Ibar - 3) + K/2 (J - 1)^2` (the compressible
neo-Hookean of Bonet & Wood), a continuum material: the same body meshed finer is the same
body, and linearised at rest it is linear elasticity of shear modulus `mu` and bulk modulus
`K`. Both constraints are zero at rest, so a resting tet carries no multipliers: the
stable neo-Hookean split (Macklin & Müller 2021), whose two constraints pull against each
other at rest, made one XPBD pass per substep unstable for tets stiff against their mass
(docs/physics.md). `Ibar - 3` and `J - 1` are formed from the displacements of the edges,
not as differences of numbers near 3 and 1, so float32 keeps them to a few ulps of the
strain. The two constraints of a tet are solved together (a 2 x 2 system per tet) with
XPBD's compliance. Every array is `[rows, ..., P]`, the population innermost, and the
arithmetic is written for how XLA's CPU backend compiles it (docs/performance.md).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from softjax.physics.types import Model

__all__ = ["J_MIN", "REST_STRAIN", "RestShape", "cross", "cube_root", "displacement", "dot3",
           "edge_cofactors", "energy_density", "multiplier_step", "rest_edges", "rest_inverse",
           "rest_metric", "rest_shape", "stored", "strain_edges", "sum3", "tet_terms"]


def cross(a, b):
    """Cross product over axis -2 of `[..., 3, P]` arrays (the population innermost)."""
    ax, ay, az = a[..., 0, :], a[..., 1, :], a[..., 2, :]
    bx, by, bz = b[..., 0, :], b[..., 1, :], b[..., 2, :]
    return jnp.stack([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx], axis=-2)


def edge_cofactors(d):
    """For edges `d` `[W, k, i, P]` (edge k from vertex 0), the cross products of each
    edge's other two, `[W, k, i, P]`: row k of `D^-1` times `det D`, and `d J / d d_k` times
    `det D_m`."""
    return jnp.stack([cross(d[:, 1], d[:, 2]), cross(d[:, 2], d[:, 0]),
                      cross(d[:, 0], d[:, 1])], 1)


def rest_inverse(vertices, tets):
    """`D_m^-1` of every tet, `[T, 3, 3]` (identity for degenerate, i.e. padded, rows)."""
    dm = jnp.swapaxes(rest_edges(vertices, tets), 1, 2)  # columns: the rest edges
    det = jnp.linalg.det(dm)
    ok = jnp.abs(det) > 1e-18
    dm = jnp.where(ok[:, None, None], dm, jnp.eye(3, dtype=dm.dtype))
    return jnp.linalg.inv(dm)


def rest_edges(vertices, tets):
    """Each tet's rest edges from its vertex 0, `[T, k, i]` (edge k, component i)."""
    p = vertices[tets]
    return p[:, 1:] - p[:, :1]


def rest_metric(vertices, tets):
    """Each tet's `Q = D_m^-1 D_m^-T` `[T, 3, 3]` and `1 / det D_m` `[T]`: with them
    `tr F^T F = sum_kl Q_kl (d_k . d_l)` and `det F = det D_s / det D_m` for the current edge
    vectors `d_k`, so a pass never forms `F` (padded rows: identity and 0)."""
    dmi = rest_inverse(vertices, tets)
    det = jnp.linalg.det(rest_edges(vertices, tets))
    ok = jnp.abs(det) > 1e-18
    return dmi @ jnp.swapaxes(dmi, 1, 2), jnp.where(ok, 1.0 / jnp.where(ok, det, 1.0), 0.0)


# Below this volume ratio a tet's isochoric term stops following J (it is undefined at J <= 0);
# the volumetric constraint alone then pushes the tet back out.
J_MIN = 0.05
# below this many rounding units of strain a tet's isochoric constraint is at rest for
# derivatives (`tet_terms`)
REST_STRAIN = 30.0


class RestShape(NamedTuple):
    """The rest shape the tet constraints pull towards, for every tet: rest edges `d0`
    `[T, k, i, P']`, their metric `Q = D^-1 D^-T` `[T, k, l, P']`, `Q d0` `[T, k, i, P']`
    and `d0_0 x d0_1` `[T, i, P']` (`P'` is 1 for the passive rest shape, shared by every
    body, and `P` under contractile muscles). Formed once a frame (`rest_shape`), so a pass
    does not recompute the products of constants."""

    edges: jax.Array
    metric: jax.Array
    metric_edges: jax.Array
    edge_cross: jax.Array


def rest_shape(model: Model, active=None) -> RestShape:
    """The passive rest shape of `model`'s tets, or with `active` (the contractile muscles'
    rest edges and metric, `actuation.active_rest`) the active one."""
    if active is None:
        d0, q = model.rest_edges[..., None], model.rest_metric[..., None]
    else:
        d0, q = active
    qd0 = jnp.sum(q[:, :, :, None] * d0[:, None], 2)  # sum_l Q_kl d0_l
    return RestShape(d0, q, qd0, cross(d0[:, 0], d0[:, 1]))


def sum3(a):
    """The sum over axis 1 (length 3) of `a`, as two adds of slices: XLA's CPU emitters
    vectorise these over the population, not a reduction that leaves `[W, P]`
    (docs/performance.md)."""
    if a.shape[-1] < 8:  # fewer bodies than vector lanes: the reduction is as fast
        return jnp.sum(a, 1)
    return a[:, 0] + a[:, 1] + a[:, 2]


def dot3(a, b):
    """The dot products over axis 1 of `[W, 3, P]` arrays, `[W, P]`."""
    return sum3(a * b)


# the initial guess of `cube_root`: `x^(-1/3)` read off the bits of `x` (the exponent is a
# base-2 logarithm), within 3.5 % for every normal `x`, and the Newton steps that take it to
# the type's rounding (the error squares each step: 3.5e-2, 2.5e-3, 1.2e-5, 3e-10, ...)
_CUBE_ROOT_GUESS = {np.dtype(np.float32): (np.int32, 0x54A2339C, 3),
                    np.dtype(np.float64): (np.int64, 0x553EF11E2C828400, 5)}


@jax.custom_jvp
def cube_root(x):
    """`x^(1/3)` for `x > 0`, within 3 rounding units of `jnp.cbrt` (1 in float32) with no
    library call: XLA's CPU backend evaluates `jnp.cbrt` one element at a time through libm
    and `exp`/`log` as polynomials, both several times the cost of these multiplies
    (docs/performance.md). Newton steps on `x^(-1/3)` (no division) from a guess read off
    the bits of `x`, then one step on the root itself; the derivative is `y / 3x`."""
    dtype = np.dtype(x.dtype)
    if dtype not in _CUBE_ROOT_GUESS:
        raise TypeError(f"cube_root takes float32 or float64, got {dtype}")
    itype, magic, steps = _CUBE_ROOT_GUESS[dtype]
    bits = jax.lax.bitcast_convert_type(x, itype)
    r = jax.lax.bitcast_convert_type(jnp.asarray(magic, itype) - bits // 3, dtype)
    for _ in range(steps):
        r = r * (4.0 - x * r * r * r) * (1.0 / 3.0)
    y = x * r * r
    return y - (y * y * y - x) * (r * r) * (1.0 / 3.0)


@cube_root.defjvp
def _cube_root_jvp(primals, tangents):
    (x,), (dx,) = primals, tangents
    y = cube_root(x)
    return y, y / (3.0 * x) * dx


def strain_edges(model: Model, x, rest: RestShape):
    """Every tet's edges at positions `x` less its rest edges, `[T, k, i, P]`: the strain a
    frame starts from, for `tet_terms`'s `start`."""
    p = x[model.mesh.tets]
    return p[:, 1:] - p[:, :1] - rest.edges


def tet_terms(model: Model, x, idx, rest: RestShape | None = None, start=None):
    """The constraint values `c` `[W, 2, P]` and their gradients with respect to the tets'
    edges `g` `[W, 2, k, i, P]` (edge k from vertex 0: vertex `k + 1` has gradient `g_k`,
    vertex 0 minus their sum) for the tet rows `idx`.

    `rest`: the rest shape to pull towards (`rest_shape`; default the passive one). The
    active strain of contractile muscles is isochoric, so `det D_a = det D_m` and
    `rest_det_inverse` holds for it too.

    `start`: with it, `x` are the vertices' displacements within a frame and `start` the
    tets' strain edges where the frame began (`strain_edges`); the strain is their sum, so
    float32 keeps it to rounding units of the strain, not of the positions (the solver's
    `step`)."""
    rest = rest_shape(model) if rest is None else rest
    t = model.mesh.tets[idx]
    p = x[t]  # [W, 4, 3, P]
    d0, q = rest.edges[idx], rest.metric[idx][:, :, :, None]  # [W, k, i, P'], [W, k, l, 1, P']
    if start is None:
        d = p[:, 1:] - p[:, :1]  # [W, k, i, P]: edge k from vertex 0, component i
        u = d - d0
    else:
        u = start[idx] + (p[:, 1:] - p[:, :1])
        d = d0 + u
    qd = jnp.sum(q * d[:, None], 2)  # sum_l Q_kl d_l, [W, k, i, P]
    # tr F^T F - 3 = sum_kl Q_kl (d_k . d_l - d0_k . d0_l) = sum_kl Q_kl (u_k . d_l + d0_k . u_l)
    ic3 = sum3(jnp.sum(u * (qd + rest.metric_edges[idx]), 1))  # [W, P]
    # d J / d d_k: the cross product of the other two edges, over det D_m
    cof = edge_cofactors(d)  # [W, k, i, P]
    inv = model.rest_det_inverse[idx][:, None]  # [W, 1]
    gj = cof * inv[:, None, None]  # [W, k, i, P]
    # J - 1, one edge at a time: det(u0, d1, d2) + det(d0_0, u1, d2) + det(d0_0, d0_1, u2)
    j1 = (dot3(u[:, 0], cof[:, 0]) + dot3(d0[:, 0], cross(u[:, 1], d[:, 2]))
          + dot3(rest.edge_cross[idx], u[:, 2])) * inv  # [W, P]
    # The `[W, P]` values below are stored as they are formed, in three steps (`stored`):
    # XLA would otherwise fuse each of them, with the sums and the cube root behind it, into
    # every kernel that reads it, and form them again there, once per element of the
    # `[W, 2, k, i, P]` gradients (docs/performance.md)
    ic3, j1 = stored(ic3, j1)
    ok = j1 > J_MIN - 1.0
    jc = jnp.maximum(1.0 + j1, J_MIN)
    j23, ic3, j1 = stored(cube_root(jc) ** 2, ic3, j1)
    # J^(2/3) - 1 = (J^2 - 1) / (J^(4/3) + J^(2/3) + 1), without cancellation near J = 1
    j23m1 = jnp.where(ok, j1 * (2.0 + j1) / (j23 * j23 + j23 + 1.0), j23 - 1.0)
    ibar3 = (ic3 - 3.0 * j23m1) / j23  # Ibar - 3 >= 0
    cd = jnp.sqrt(jnp.maximum(ibar3, 0.0) + 1e-20)
    # d Ibar = J^(-2/3) d tr F^T F - 2/3 J^(-5/3) tr F^T F d J (J held where clamped)
    dj = jnp.where(ok, (2.0 / 3.0) * (ic3 + 3.0) / (j23 * jc), 0.0)
    # `sqrt(Ibar - 3)` has no derivative at rest: its gradient's direction turns with the
    # rounding of a tet that is not deformed, and the derivative of that gradient goes as
    # 1 / C_D. A rollout differentiated through tets at rest to within rounding (a body in
    # free fall, float32) then multiplies these by the thousand and overflows within a few
    # frames. Below `REST_STRAIN` the isochoric term is held constant for derivatives; the
    # values are unchanged.
    at_rest = ibar3 < (REST_STRAIN * jnp.finfo(ibar3.dtype).eps) ** 2
    cd = jnp.where(at_rest, jax.lax.stop_gradient(cd), cd)
    j23, dj, cd = stored(j23, dj, cd)
    gd = (2.0 * qd / j23[:, None, None] - dj[:, None, None] * gj) / (2.0 * cd[:, None, None])
    gd = jnp.where(at_rest[:, None, None], jax.lax.stop_gradient(gd), gd)
    # not stored: each consumer (the Gram sums, vertex 0's sum, the displacement) forms
    # the gradients from the stored `qd`, cofactors and `[W, P]` values, cheaper than
    # writing and reading them (docs/performance.md)
    return t, jnp.stack([cd, j1], 1), jnp.stack([gd, gj], 1)


def stored(*rows):
    """`rows` (arrays of one shape, `[W, P]`) as they are, computed once: stacked behind an
    `optimization_barrier`. XLA materialises a stack read by several kernels, and the barrier
    keeps its simplifier from turning the stack's slices back into the values; a barrier on
    the values alone does not stop them being fused into, and recomputed by, each consumer
    (docs/performance.md)."""
    stack = jax.lax.optimization_barrier(jnp.stack(rows, 1))
    return tuple(stack[:, i] for i in range(len(rows)))


def energy_density(f):
    """`(Ibar - 3) / 2` and `(J - 1)^2 / 2` of deformation gradients `f` `[..., 3, 3]`: the
    energy per unit volume is `mu` times the first plus `K` times the second (the reference
    for the constraints above, `physics.statics`)."""
    j = jnp.linalg.det(f)
    jc = jnp.maximum(j, J_MIN)
    ibar = jnp.sum(f * f, (-2, -1)) / jnp.cbrt(jc) ** 2
    return (ibar - 3.0) / 2.0, (j - 1.0) ** 2 / 2.0


def displacement(model: Model, t, g, lam):
    """The positions' change `W grad C^T lam`, `[W, 4, 3, P]`, of multipliers `lam`
    `[W, 2, P]` and edge gradients `g` `[W, 2, k, i, P]` (`tet_terms`)."""
    w = model.inv_mass[t][:, :, None, None]  # [W, 4, 1, 1]
    e = g[:, 0] * lam[:, 0, None, None] + g[:, 1] * lam[:, 1, None, None]  # [W, k, i, P]
    return w * jnp.concatenate([-jnp.sum(e, 1, keepdims=True), e], 1)


def multiplier_step(model: Model, t, g, c, stiff, valid):
    """The XPBD step of the multipliers of one pass's tets, a 2 x 2 solve per tet:
    `[G + A] dlam = -c` with `G = grad C W grad C^T` and `A = diag(1 / stiff)`.

    `g` are the edge gradients `[W, 2, k, i, P]` (`tet_terms`): vertex `k + 1` has `g_k`,
    vertex 0 `-sum_k g_k`. `stiff` `[W, 2, P]` is the constraints' stiffness times `V0 h^2`
    (the inverse of XPBD's alpha tilde); the system is written multiplied through by
    `diag(stiff)`, so padded rows (stiff 0) give 0, not 0 / 0. Returns `dlam` `[W, 2, P]`."""
    w = model.inv_mass[t]  # [W, 4]
    wk, w0 = w[:, 1:, None, None], w[:, 0, None, None]
    s = jnp.sum(g, 2)  # [W, 2, i, P]: minus vertex 0's gradients

    def gram(a, b):  # [W, P]
        return sum3(jnp.sum(wk * g[:, a] * g[:, b], 1) + w0 * s[:, a] * s[:, b])

    g00, g01, g11 = gram(0, 0), gram(0, 1), gram(1, 1)
    k0, k1 = stiff[:, 0], stiff[:, 1]
    r0, r1 = k0 * c[:, 0], k1 * c[:, 1]
    n00, n01, n10, n11 = 1.0 + k0 * g00, k0 * g01, k1 * g01, 1.0 + k1 * g11
    det = n00 * n11 - n01 * n10  # >= 1: G is positive semi-definite
    d0 = -(n11 * r0 - n01 * r1) / det
    d1 = -(n00 * r1 - n10 * r0) / det
    return jnp.where(valid[:, None, None], jnp.stack([d0, d1], 1), 0.0)
