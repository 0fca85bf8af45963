"""One frame of the solver, as a short list of named stages (`step`), and the passes that
project the material's constraints: graph-coloured Gauss-Seidel and averaged Jacobi.

Every body is projected by Gauss-Seidel: a body without a colouring is coloured in `init`.
Averaged Jacobi (over all tets) is gone: averaging scales each correction by `1 / n`, which
moves the fixed point itself, and a body on it rested as if its material were ~n times
softer, at any substep count (docs/physics.md). It survives only for the few rows an
overflowed colouring misses ("hybrid").
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from softjax.physics import actuation, bodies, constraints, contact, damping
from softjax.physics.material import moduli
from softjax.physics.types import Model, SimState

__all__ = ["Parameters", "UNROLL_COLOURS", "colour_step", "gauss_seidel", "inverted", "jacobi",
           "position_rows", "project", "row_order", "spread_rows", "step"]


def spread_rows(num_rows: int):
    """The rows `0 .. num_rows - 1` in an order where neighbours are far apart: row
    `i * s mod num_rows`, `s` coprime with `num_rows` near `0.618 num_rows` (a host table).

    Rows stored in mesh order share vertices with their neighbours, and a scatter-add into
    one vertex several times in a row waits on each add; spread out, it does not."""
    step = max(1, round(num_rows * 0.6180339887))
    while math.gcd(step, num_rows) != 1:
        step += 1
    return (np.arange(num_rows, dtype=np.int64) * step % max(num_rows, 1)).astype(np.int32)


def row_order(num_rows: int, segments: int):
    """`spread_rows` within each of `segments` equal blocks of rows (the bodies of a disjoint
    mesh), so that a body's rows are summed in the order they are when it is alone."""
    per_body = num_rows // segments
    return (np.arange(segments, dtype=np.int32)[:, None] * per_body
            + spread_rows(per_body)[None]).reshape(-1)


class Parameters:
    """The per-frame material of every body (`[P]` leaves) and the rows' stiffness."""

    def __init__(self, model: Model, factor, active=None, origin=None):
        cfg, mat = model.config, model.material
        # the rest shape the tets pull towards: the contractile muscles' (`active`) or the
        # passive one, with its products formed once a frame
        self.rest = constraints.rest_shape(model, active)
        # with `origin` (the positions where the frame began), the pass moves displacements
        # from them, and the tets' strain there is formed once (`constraints.tet_terms`)
        self.start = None if origin is None else constraints.strain_edges(model, origin,
                                                                          self.rest)
        self.mu, self.bulk = moduli(mat.stretching_stiffness * factor,
                                    mat.volume_stiffness * factor, cfg)  # [P]
        self.moduli = jnp.stack([self.mu, self.bulk], 0)  # [2, P]

    def stiffness(self, model: Model, idx, h):
        """Stiffness times `V0 h^2` of tet rows `idx`, `[W, 2, P]` (the position pass)."""
        return (jnp.abs(model.rest_volume[idx]) * h * h)[:, None, None] * self.moduli[None]


def position_rows(model: Model, params: Parameters, h):
    """The position pass's row update: the tets' XPBD step towards their constraints."""

    def update(x, idx, valid):
        t, c, g = constraints.tet_terms(model, x, idx, params.rest, params.start)
        dlam = constraints.multiplier_step(model, t, g, c, params.stiffness(model, idx, h),
                                           valid)
        return t, constraints.displacement(model, t, g, dlam)

    return update


UNROLL_COLOURS = 40  # the most colours whose forward Gauss-Seidel pass is unrolled


def _sweep(colour, a, table, consts, unroll):
    """`colour` over the rows of `table` in order, from positions `a`."""
    return jax.lax.scan(lambda a, row: (colour(a, row, *consts), None), a, table,
                        unroll=unroll)[0]


@functools.partial(jax.custom_jvp, nondiff_argnums=(0,))
def _unrolled_sweep(colour, a, table, *consts):
    """`_sweep` unrolled; differentiated through the looped one: an unrolled pass costs ~5x
    the compile and ~2x the run time under `jax.grad` (BENCHMARKS.md, '## Colour loop')."""
    return _sweep(colour, a, table, consts, True)


@_unrolled_sweep.defjvp
def _unrolled_sweep_jvp(colour, primals, tangents):
    looped = lambda a, table, *consts: _sweep(colour, a, table, consts, 1)
    return jax.jvp(looped, primals, tangents)


def colour_step(model: Model, update):
    """One colour of a Gauss-Seidel pass: `(a, row) -> a` with the tets of table row `row`
    projected together (they share no vertex)."""

    def colour(a, row):
        idx = jnp.maximum(row, 0)
        t, d = update(a, idx, (row >= 0) & model.mesh.tet_mask[idx])
        return a.at[t].add(d)

    return colour


def gauss_seidel(model: Model, a, update):
    """Gauss-Seidel over the tet colours: one colour's tets share no vertex, so they are
    solved together exactly; colours go one after another. `a` is the positions `[V, 3, P]`,
    `update(a, idx, valid)` gives the rows' vertices and changes."""
    colour, table = colour_step(model, update), model.mesh.tet_colours
    # The forward pass of a population (P > 1) over a short table (the caterpillars: 24-34
    # colours) is unrolled: the loop's own overhead per colour costs 15-20 % of a rollout
    # there. Otherwise it is looped: unrolled, a long table (grown bodies: 48) compiles 4x
    # slower to run some 15 % faster, and one body (P = 1) 5x slower for some 20 %: a
    # replay, an export or a test, one rollout each, pays the compile. A derivative is
    # always taken through the loop (`_unrolled_sweep`).
    # BENCHMARKS.md, '## Colour loop'.
    if table.shape[0] > UNROLL_COLOURS or a.shape[-1] == 1:
        if model.segments > 1:
            # a disjoint mesh's table is coloured in jit (grown or packed bodies): its
            # greedy colours fill from the lowest, so the last of its 48 are often empty for
            # every body; such a colour is skipped. (Not for one body: `jax.vmap` over bodies
            # would turn the branch into a select that computes the pass anyway.)
            step = colour
            colour = lambda a, row: jax.lax.cond(jnp.any(row >= 0), step, lambda a, _: a,
                                                 a, row)
        return _sweep(colour, a, table, (), 1)
    # the custom_jvp differentiates its explicit arguments only: the step's closure is
    # made explicit (`consts`)
    converted, consts = _closure_convert(colour, a, table[0])
    return _unrolled_sweep(converted, a, table, *consts)


def _closure_convert(fun, *example):
    """`(converted, consts)`: `fun` as a function of its arguments and then of every value it
    closes over (`consts`), itself closing over none.

    `jax.closure_convert` hoists only the closed-over values that can carry a tangent; a
    bool or int tracer (a tet mask, the tet indices) stays in the converted function, and
    a `custom_jvp`'s function argument that closes over a tracer leaks it when the call is
    staged out and differentiated later, as under `jax.checkpoint` (jax-ml/jax#14009 and
    #20889). Here every constant of the traced `fun` is hoisted.
    """
    closed, out_shape = jax.make_jaxpr(fun, return_shape=True)(*example)
    jaxpr, num_consts = closed.jaxpr, len(closed.consts)
    out_tree = jax.tree.structure(out_shape)

    def converted(*args_and_consts):
        split = len(args_and_consts) - num_consts
        args, consts = args_and_consts[:split], args_and_consts[split:]
        out = jax.core.eval_jaxpr(jaxpr, consts, *jax.tree.leaves(args))
        return jax.tree.unflatten(out_tree, out)

    return converted, list(closed.consts)


def jacobi(model: Model, a, update):
    """The tets of `model.jacobi_rows` (those a colouring missed) all at once, each change
    scaled by `omega / n`, `n` the most such tets at any of its vertices: the changes stay
    equal and opposite within each tet, so momentum is kept. Averaging softens these tets;
    `docs/physics.md` says why a body should not rely on it."""
    # a packed mesh's bodies are not equal blocks: one spread over all its rows
    idx = row_order(model.mesh.tets.shape[0],
                    model.segments if model.vertex_body is None else 1)
    t, d = update(a, idx, model.jacobi_rows[idx])
    scale = model.config.omega / jnp.max(model.jacobi_count[t], axis=-1)  # [W]
    return a.at[t].add(d * scale[:, None, None, None])


def project(model: Model, a, update):
    """One pass of `update` over every tet: Gauss-Seidel over the colour table, then the
    rows it misses (none for a complete colouring) by Jacobi."""
    a = gauss_seidel(model, a, update)
    if model.config.solver == "hybrid":
        # a full pass over the rows: skipped when the colouring missed none (most grown
        # bodies; under vmap over bodies the cond computes both sides and selects)
        a = jax.lax.cond(model.any_jacobi, lambda a: jacobi(model, a, update),
                         lambda a: a, a)
    return a


def inverted(model: Model, x):
    """Which real tets are turned inside out, `bool[T, P]`."""
    p = x[model.mesh.tets]  # [T, 4, 3, P]
    d1, d2, d3 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0], p[:, 3] - p[:, 0]
    return (jnp.sum(d1 * constraints.cross(d2, d3), 1) < 0) & model.mesh.tet_mask[:, None]


def _check_failures(model: Model, state: SimState, x, v) -> SimState:
    """Flag bodies with a non-finite or exploded state (or, if asked, an inverted tet) and
    freeze them at their last good state, so they never poison later arithmetic."""
    cfg = model.config
    good = jnp.isfinite(x) & jnp.isfinite(v) & (jnp.abs(x) < 1e3)  # [V, 3, P]
    if model.segments == 1:
        ok = jnp.all(good, (0, 1)) & ~state.failed  # [P]
        if cfg.fail_on_inversion:
            ok = ok & ~jnp.any(inverted(model, x), 0)
        keep = ok
    else:  # per body of a disjoint mesh (P = 1): [segments]
        bad = bodies.vertex_sum(model, (~jnp.all(good, (1, 2))).astype(jnp.int32)) > 0
        if cfg.fail_on_inversion:
            bad = bad | bodies.tet_any(model, inverted(model, x)[:, 0])
        ok = ~bad & ~state.failed
        keep = bodies.to_vertices(model, ok)[:, None, None]
    return SimState(positions=jnp.where(keep, x, state.positions),
                    velocities=jnp.where(keep, v, jnp.zeros_like(v)),
                    step=state.step + 1, failed=~ok)


def step(model: Model, state: SimState) -> SimState:
    """Advance one frame of `config.dt`. Pure and jittable.

    Contractile muscles (`muscle_model` "contract") set the tets' rest state for the frame;
    force muscles add their pull to the prediction. Then
    `config.substeps` substeps, each: predict (gravity and force muscles), project the tets,
    hold the hanging nodes, resolve the ground with friction, take the velocity from the
    displacement and (with a viscosity) decay the tets' strain rate.
    Then, once a frame, damp each body's deformation velocity.

    Within the frame the substeps move the vertices' displacements from where the frame
    began, not their positions: a substep's change, `h^2 g` and less, is a few rounding units
    of a float32 position half a metre up, and a resting body moved in positions jittered by
    3 % of its sag at 96 substeps and 22 % at 192 (docs/physics.md). The positions are
    rounded once a frame."""
    cfg = model.config
    h = cfg.dt / cfg.substeps
    t = state.step.astype(state.positions.dtype)
    x0 = state.positions
    contract = model.muscles is not None and cfg.muscle_model == "contract"
    active = actuation.active_rest(model, t) if contract else None
    params = Parameters(model, actuation.stiffness_factor(model, t), active, origin=x0)
    elastic = position_rows(model, params, h)
    ties = contact.tie_offsets(model, x0)

    moving = (model.inv_mass > 0)[:, None, None]
    accel = jnp.zeros_like(x0).at[:, 2].add(-cfg.gravity)
    if model.muscles is not None and not contract:
        accel = accel + actuation.muscle_accelerations(model, x0, t)
    accel = accel * moving
    if cfg.viscosity > 0:
        viscous = damping.viscous_weights(model, h)  # the same in every substep

    def substep(_, carry):
        u_start, v = carry
        v = v + h * accel
        predicted = u_start + h * v
        u = project(model, predicted, elastic)
        u = contact.project_ties(model, u, ties)
        if cfg.ground:
            u = contact.ground_contact(model, u, u_start, model.material.friction, x0[:, 2])
        # v = (u - u_start) / h, as the change from the prediction's velocity
        v = v + (u - predicted) / h
        if cfg.viscosity > 0:
            v = damping.strain_rate_decay(model, x0 + u, v, viscous)
        return u, v

    u, v = jax.lax.fori_loop(0, cfg.substeps, substep,
                             (jnp.zeros_like(x0), state.velocities))
    x = x0 + u
    v = damping.damp_deformation(model, x, v, model.material.damping * cfg.damping_rate, cfg.dt)
    return _check_failures(model, state, x, v)
