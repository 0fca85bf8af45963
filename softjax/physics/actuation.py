"""What drives a body: the muscles' square waves (gait schemes) and the stiffness cycle
(developmental)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from softjax.physics.constraints import cube_root, edge_cofactors
from softjax.physics.types import Model

__all__ = ["active_rest", "drive", "muscle_accelerations", "muscle_fibres", "muscle_patches",
           "segment_distance", "smooth_square_wave", "square_wave", "stiffness_factor"]


def square_wave(t, period, phase, duty):
    """1.0 while a muscle fires at step `t`, else 0.0 (hard edges)."""
    u = jnp.mod(t - phase, period)
    return ((t >= phase) & (u < duty * period)).astype(jnp.result_type(float))


def smooth_square_wave(t, period, phase, duty, temperature):
    """A sigmoid-smoothed square wave, differentiable in period, phase and duty.

    `cos(2 pi (u - duty/2)) > cos(pi duty)` holds exactly while the phase fraction `u` lies in
    `(0, duty)`, so a sigmoid of the difference is a periodic, everywhere-smooth square wave
    whose edges are about `temperature` steps wide; a second sigmoid delays the first edge.
    """
    u = (t - phase) / period
    gap = jnp.cos(2 * jnp.pi * (u - duty / 2)) - jnp.cos(jnp.pi * duty)
    # the slope of `gap` at an edge is 2 pi sin(pi duty) / period per step
    slope = 2 * jnp.pi * jnp.maximum(jnp.sin(jnp.pi * duty), 1e-3) / period
    on = jax.nn.sigmoid(gap / (slope * temperature))
    return on * jax.nn.sigmoid((t - phase) / temperature + 2.0)


def drive(config, t, period, phase, duty):
    """The square wave at step `t`, or with `config.smooth_wave` its smoothed version (edges
    about `config.wave_temperature` steps wide): what muscles and the stiffness cycle follow."""
    if config.smooth_wave:
        return smooth_square_wave(t, period, phase, duty, config.wave_temperature)
    return square_wave(t, period, phase, duty)


def stiffness_factor(model: Model, t):
    """The stiffness cycle's factor at step `t`: 1, or `cycle.low` in a period's second half
    (a `drive` of duty 0.5 delayed by half a period)."""
    cycle = model.cycle
    if cycle is None:
        return 1.0
    in_low = drive(model.config, t, cycle.period, cycle.period / 2, 0.5)
    return cycle.low * in_low + (1.0 - in_low)  # exactly `low` and 1 for a hard wave


def muscle_patches(rest, mass, vertex_mask, pairs, radius: float):
    """Each muscle end's patch as weights over the vertices, `[M, 2, V, P]` for `pairs`
    `i32[M, 2, P]`: mass times `(1 - (d / radius)^2)^2` for the vertices `d < radius` from the
    end's vertex at rest (`rest` `[V, 3]`), normalised per end. The end's own vertex always
    has weight > 0, so a radius below the mesh spacing is the point muscle."""
    d = jnp.linalg.norm(rest[pairs][..., None, :] - rest, axis=-1)  # [M, 2, P, V]
    q = jnp.minimum(d / radius, 1.0)
    w = jnp.where(vertex_mask, mass * (1.0 - q * q) ** 2, 0.0)
    w = w / jnp.maximum(jnp.sum(w, -1, keepdims=True), 1e-30)
    return jnp.moveaxis(w, 2, 3)


def muscle_accelerations(model: Model, x, t):
    """Equal and opposite forces along the line between each firing muscle's two ends, as
    accelerations `[V, 3, P]` (held for the frame: muscles switch per step, as in PhysX). An
    end is its vertex, or with `config.muscle_radius` its patch (`muscle_patches`): the pull
    acts along the line between the patches' weighted centres and is shared by weight."""
    m, cfg = model.muscles, model.config
    on = drive(cfg, t, m.period, m.phase, m.duty) * m.active  # [M, P]
    if model.patch is not None:
        return _patch_accelerations(model, x, on)
    body = jnp.arange(x.shape[-1])[None, :]
    a, b = m.pairs[:, 0], m.pairs[:, 1]  # [M, P]
    d = x[b, :, body] - x[a, :, body]  # [M, P, 3]
    u = d / jnp.sqrt(jnp.sum(d * d, -1, keepdims=True) + 1e-12)
    f = (cfg.muscle_force * on)[..., None] * u
    force = jnp.zeros_like(x).at[a, :, body].add(f).at[b, :, body].add(-f)
    return force * model.inv_mass[:, None, None]


def _patch_accelerations(model: Model, x, on):
    w = model.patch  # [M, 2, V, P]
    centre = jnp.einsum("mevp,vip->mepi", w, x)  # [M, 2, P, 3]
    d = centre[:, 1] - centre[:, 0]  # [M, P, 3]
    u = d / jnp.sqrt(jnp.sum(d * d, -1, keepdims=True) + 1e-12)
    f = (model.config.muscle_force * on)[..., None] * u  # [M, P, 3], on end 0 towards end 1
    force = jnp.einsum("mvp,mpi->vip", w[:, 0] - w[:, 1], f)
    return force * model.inv_mass[:, None, None]


def segment_distance(points, a, b):
    """Distance of `points` `[N, 3]` from the segments `a -> b` `[M, 3, P]`, `[M, N, P]`."""
    ab = b - a  # [M, 3, P]
    ap = points[None, :, :, None] - a[:, None]  # [M, N, 3, P]
    s = jnp.sum(ap * ab[:, None], 2) / jnp.maximum(jnp.sum(ab * ab, 1), 1e-30)[:, None]
    closest = ap - jnp.clip(s, 0.0, 1.0)[:, :, None] * ab[:, None]
    return jnp.sqrt(jnp.sum(closest * closest, 2))


def muscle_fibres(rest, tets, tet_mask, pairs, radius):
    """Where each contractile muscle acts: its unit rest direction `[M, 3, P]` (from its first
    attachment vertex to its second) and its weight over the tets `[M, T, P]`, by the distance
    `d` of each tet's rest centroid from the muscle's rest segment: 1 for `d <= radius / 2`,
    then a smoothstep down to 0 at `d = radius` (0 for padded tets), divided by the tet's sum
    over the muscles where that exceeds 1: overlapping muscles share a tet, so that no tet is
    contracted by more than `contraction` (`active_rest`). `rest` `[V, 3]`, `pairs`
    `i32[M, 2, P]`."""
    a = jnp.moveaxis(rest[pairs[:, 0]], -1, 1)  # [M, 3, P]
    b = jnp.moveaxis(rest[pairs[:, 1]], -1, 1)
    d = b - a
    direction = d / jnp.maximum(jnp.linalg.norm(d, axis=1, keepdims=True), 1e-30)
    centres = jnp.mean(rest[tets], 1)  # [T, 3]
    q = jnp.clip(2.0 * segment_distance(centres, a, b) / radius - 1.0, 0.0, 1.0)
    weight = (1.0 - q * q * (3.0 - 2.0 * q)) * tet_mask[None, :, None]
    weight = weight / jnp.maximum(jnp.sum(weight, 0, keepdims=True), 1.0)
    return direction, weight.astype(rest.dtype)


def active_rest(model: Model, t):
    """The tets' active rest shape under the contractile muscles at step `t`
    (`config.muscle_model` "contract"): rest edges `f[T, k, i, P]` and their metric
    `D_a^-1 D_a^-T` `f[T, k, l, P]`, for the tets' constraints to use in place of the rest
    shape's.

    A firing muscle shortens the tissue around it along its rest direction `m` and widens it
    across, keeping the volume: an active strain `F_a`, and the elastic part `F_e = F F_a^-1`
    carries the energy, so the active rest edges are `D_a = F_a D_m`. Per tet,
    `G = sum w on m m^T` over the muscles (`w` the weights of `muscle_fibres`, which sum to
    at most 1, `on` the wave), and `F_a = (I - k G) / det(I - k G)^(1/3)` with
    `k = 1 - (1 - contraction)^(3/2)`: symmetric, isochoric (`J` is untouched), the exact
    contraction by `1 - contraction` along `m` of one fully weighted muscle, never more than
    that wherever muscles overlap, and the identity where none fires. The rest edges follow
    the contracted shape, so a tet at its active rest has edge displacements near zero and
    its constraints keep float32's precision there, as at the passive rest."""
    m, cfg = model.muscles, model.config
    on = drive(cfg, t, m.period, m.phase, m.duty) * m.active  # [M, P]
    # The products below are sums of broadcast products over small axes, not `einsum`s:
    # with the population innermost an `einsum` compiles to batched 3 x 3 matrix products
    # and their transposes, several times slower here (docs/performance.md).
    u = model.fibre_direction  # [M, 3, P]
    weight = on[:, None] * model.fibre_weight  # [M, T, P]
    g = jnp.sum(weight[:, :, None, None] * (u[:, :, None] * u[:, None])[:, None], 0)  # [T,3,3,P]
    k = 1.0 - (1.0 - cfg.contraction) ** 1.5
    eye = jnp.eye(3, dtype=g.dtype)[None, :, :, None]
    a = eye - k * g
    # `a` is symmetric, so its cofactor matrix (`edge_cofactors`, rows crossed) is its adjugate
    adj = edge_cofactors(a)
    det = jnp.sum(a[:, 0] * adj[:, 0], 1)  # [T, P], >= (1 - contraction)^(9/2)
    root = cube_root(det)
    # as changes of the rest shape's, so that where no muscle fires they are exactly it
    fa = a / root[:, None, None] - eye
    d0 = model.rest_edges[..., None]  # [T, k, j, 1]
    edges = d0 + jnp.sum(fa[:, None] * d0[:, :, None], 3)  # d0_k + sum_j (F_a - I)_ij d0_kj
    inv = adj / (root * root)[:, None, None]  # F_a^-1
    inv2 = jnp.sum(inv[:, :, :, None] * inv[:, None], 2) - eye  # F_a^-2 - I, [T, i, l, P]
    dinv = model.rest_inverse[..., None]  # D_m^-1, [T, k, i, 1]
    left = jnp.sum(dinv[:, :, :, None] * inv2[:, None], 2)  # D_m^-1 (F_a^-2 - I), [T, k, j, P]
    metric = model.rest_metric[..., None] + jnp.sum(left[:, :, None] * dinv[:, None], 3)
    return edges, metric
