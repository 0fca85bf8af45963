"""What drives a body: the muscles' square waves (gait schemes) and the stiffness cycle
(developmental)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from softjax.physics.types import Model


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
