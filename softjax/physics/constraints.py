"""The material's constraints: two per tet, from the stable neo-Hookean energy.

For a tet with rest edge matrix `D_m` and deformation gradient `F = D_s D_m^-1`
(Macklin & Müller 2021, *A Constraint-based Formulation of Stable Neo-Hookean Materials*):

* deviatoric `C_D = sqrt(tr F^T F)`, compliance `1 / (mu V0)`;
* hydrostatic `C_H = det F - gamma`, `gamma = 1 + mu / lam`, compliance `1 / (lam V0)`.

Their energies sum to `V0 psi` with `psi` the stable neo-Hookean density, a continuum
material: the same body meshed finer is the same body. The two constraints of a tet are
solved together (a 2 x 2 system per tet) with XPBD's compliance. Every array is
`[rows, ..., P]`, the population innermost.
"""

from __future__ import annotations

import jax.numpy as jnp

from softjax.physics.types import Model


def cross(a, b):
    """Cross product over axis -2 of `[..., 3, P]` arrays (the population innermost)."""
    ax, ay, az = a[..., 0, :], a[..., 1, :], a[..., 2, :]
    bx, by, bz = b[..., 0, :], b[..., 1, :], b[..., 2, :]
    return jnp.stack([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx], axis=-2)


def rest_inverse(vertices, tets):
    """`D_m^-1` of every tet, `[T, 3, 3]` (identity for degenerate, i.e. padded, rows)."""
    p = vertices[tets]
    dm = jnp.swapaxes(p[:, 1:] - p[:, :1], 1, 2)  # columns are the rest edges from vertex 0
    det = jnp.linalg.det(dm)
    ok = jnp.abs(det) > 1e-18
    dm = jnp.where(ok[:, None, None], dm, jnp.eye(3, dtype=dm.dtype))
    return jnp.linalg.inv(dm)


def rest_metric(vertices, tets):
    """Each tet's `Q = D_m^-1 D_m^-T` `[T, 3, 3]` and `1 / det D_m` `[T]`: with them
    `tr F^T F = sum_kl Q_kl (d_k . d_l)` and `det F = det D_s / det D_m` for the current edge
    vectors `d_k`, so a pass never forms `F` (padded rows: identity and 0)."""
    dmi = rest_inverse(vertices, tets)
    p = vertices[tets]
    det = jnp.linalg.det(p[:, 1:] - p[:, :1])
    ok = jnp.abs(det) > 1e-18
    return dmi @ jnp.swapaxes(dmi, 1, 2), jnp.where(ok, 1.0 / jnp.where(ok, det, 1.0), 0.0)


def tet_terms(model: Model, x, idx, gamma):
    """The constraint values `c` `[W, 2, P]` and their gradients `g` `[W, 2, 4, 3, P]` for
    the tet rows `idx`; `gamma` `[P]` is the hydrostatic rest offset."""
    t = model.mesh.tets[idx]
    p = x[t]  # [W, 4, 3, P]
    d = p[:, 1:] - p[:, :1]  # [W, k, i, P]: edge k from vertex 0, component i
    q = model.rest_metric[idx]  # [W, k, l]
    dot = lambda a, b: jnp.sum(d[:, a] * d[:, b], 1)  # [W, P]
    ic = (q[:, 0, 0, None] * dot(0, 0) + q[:, 1, 1, None] * dot(1, 1)
          + q[:, 2, 2, None] * dot(2, 2) + 2.0 * (q[:, 0, 1, None] * dot(0, 1)
                                                  + q[:, 0, 2, None] * dot(0, 2)
                                                  + q[:, 1, 2, None] * dot(1, 2)))
    cd = jnp.sqrt(jnp.maximum(ic, 0.0) + 1e-12)
    # d C_D / d d_k = sum_l Q_kl d_l / C_D
    gd = jnp.sum(q[:, :, :, None, None] * d[:, None], 2) / cd[:, None, None]  # [W, k, i, P]
    # d det F / d d_k: the cross product of the other two edges, over det D_m
    c12, c20, c01 = cross(d[:, 1], d[:, 2]), cross(d[:, 2], d[:, 0]), cross(d[:, 0], d[:, 1])
    inv = model.rest_det_inverse[idx][:, None, None]
    gh = jnp.stack([c12, c20, c01], 1) * inv[:, None]  # [W, k, i, P]
    det = jnp.sum(d[:, 0] * c12, 1) * inv[:, 0]  # [W, P]
    g = jnp.stack([gd, gh], 1)  # [W, 2, 3, 3, P]
    g = jnp.concatenate([-jnp.sum(g, 2, keepdims=True), g], 2)  # [W, 2, 4, 3, P]
    c = jnp.stack([cd, det - gamma[None]], 1)  # [W, 2, P]
    return t, c, g


def displacement(model: Model, t, g, lam):
    """The positions' change `W grad C^T lam`, `[W, 4, 3, P]`, of multipliers `lam`
    `[W, 2, P]`."""
    w = model.inv_mass[t][:, :, None, None]  # [W, 4, 1, 1]
    return w * (g[:, 0] * lam[:, 0, None, None] + g[:, 1] * lam[:, 1, None, None])


def multiplier_step(model: Model, t, g, c, stiff, valid):
    """The XPBD step of the multipliers of one pass's tets, a 2 x 2 solve per tet:
    `[G + A] dlam = -c` with `G = grad C W grad C^T` and `A = diag(1 / stiff)`.

    `stiff` `[W, 2, P]` is the constraints' stiffness times `V0 h^2` (the inverse of XPBD's
    alpha tilde); the system is written multiplied through by `diag(stiff)`, so padded rows
    (stiff 0) give 0, not 0 / 0. Returns `dlam` `[W, 2, P]`."""
    w = model.inv_mass[t][:, None, :, None, None]  # [W, 1, 4, 1, 1]
    wg = w * g
    gram = lambda a, b: jnp.sum(wg[:, a] * g[:, b], (1, 2))  # [W, P]
    g00, g01, g11 = gram(0, 0), gram(0, 1), gram(1, 1)
    k0, k1 = stiff[:, 0], stiff[:, 1]
    r0, r1 = k0 * c[:, 0], k1 * c[:, 1]
    n00, n01, n10, n11 = 1.0 + k0 * g00, k0 * g01, k1 * g01, 1.0 + k1 * g11
    det = n00 * n11 - n01 * n10  # >= 1: G is positive semi-definite
    d0 = -(n11 * r0 - n01 * r1) / det
    d1 = -(n00 * r1 - n10 * r0) / det
    return jnp.where(valid[:, None, None], jnp.stack([d0, d1], 1), 0.0)
