"""Jittable growth of tetrahedral bodies by the face-encoding L-system.

`grow(genome, iterations, capacity)` is pure JAX: every buffer has a static size (a
`Capacity`), `iterations` is traced (changing it does not recompile), and
`jax.vmap(grow, in_axes=(0, None, None))` grows a whole population in one compiled call.
The semantics are docs/design.md's "Growth" section with the choices written down in
`softjax.lsystem.reference`, the plain-Python reference this module is tested against.

How one iteration runs. The queue is an array of face slots (a face is slot `4 * row + k` of
the tet in `row`, local face `k` as in `TET_FACES`, with a stored rotation that says which
vertex is its `a`). Relabels change no geometry, so they are applied all at once; only grow
and divide entries go through a sequential `while_loop`, one O(1) step each:

- An entry is valid at its turn iff its tet was not divided earlier in the iteration
  (`divided_at[row] >= position`): nothing else removes a face that is in the queue.
- A divide reads the current label of its tet's other faces without having applied the
  relabels: a face whose (relabel) entry came earlier has its relabelled label.
- Places are looked up in a spatial hash (cells of 4 x tolerance, a point's 2x2x2 block of
  cells covers its tolerance ball), so finding a neighbour's hanging node or a vertex where an
  apex would go costs O(1), not O(vertices).
- When fewer than 7 tets fit, divides cannot apply and the loop jumps to the next grow; when
  none fits it stops: a saturated body costs only the vectorised part of an iteration.

A step (`_step`) reads the next `_RUN` entries (`_read_entries`), decides either the first
one's divide or the run of grows up to the next divide, and returns its heap changes as one list of
writes, stage by stage (`_vertex_writes`, ..., `_outcome_writes`); they are written at the
start of the next step (see `_apply`).

Afterwards the next queue is assembled with prefix sums: each entry contributes its face
(relabelled, skipped or blocked) if the face survived the iteration, or its new faces.

Modules, one concept each: `tables` (the static tables of a divide), `heap` (the flat `i32`
array the step writes, and its layout), `bits` (values as heap bits), `spatial_hash` (the
O(1) lookup of a vertex near a point), `state` (the state between iterations and the seed),
`decisions` (what a step reads and decides), `writes` (a step's heap writes, stage by
stage), `iteration` (one iteration and the loop over them), `finalize` (the `Grown`
result); the entry points `grow` and `trajectory` are here.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from softjax.lsystem.genome import SEED, check_genome
from softjax.lsystem.growth.finalize import _finalize
from softjax.lsystem.growth.iteration import _advance, _develop, _full_iteration
from softjax.lsystem.growth.spatial_hash import _Space
from softjax.lsystem.growth.state import _initial_state
from softjax.lsystem.spec import MIN_EDGE, SEED_EDGE, Capacity, Grown

__all__ = ["grow", "trajectory"]


def _rules(genome):
    genome = genome.astype(jnp.int32)
    return genome[:, 0], genome[:, 1:]


def _grow_impl(genome, iterations, capacity: Capacity, seed_edge: float):
    space = _Space(capacity, seed_edge)
    ops, labels = _rules(genome)
    min_edge = np.float32(MIN_EDGE * seed_edge)
    iterations = jnp.clip(iterations, 0, capacity.max_iterations)
    state = _initial_state(genome, capacity, space, seed_edge)
    state = _develop(state, ops, labels, iterations, capacity, space, min_edge)
    return _finalize(state, capacity, space)


def _trajectory_impl(genome, iterations: int, capacity: Capacity, seed_edge: float):
    space = _Space(capacity, seed_edge)
    ops, labels = _rules(genome)
    min_edge = np.float32(MIN_EDGE * seed_edge)
    state = _initial_state(genome, capacity, space, seed_edge)

    def stage(s, i):  # stage 0 is the seed; one finalize in the program compiles faster
        s = jax.lax.cond(
            i > 0, lambda s: _advance(_full_iteration(s, ops, labels, capacity, space, min_edge)),
            lambda s: s, s)
        return s, _finalize(s, capacity, space)

    _, stages = jax.lax.scan(stage, state, jnp.arange(iterations + 1))
    return stages


_DEFAULT_CAPACITY = Capacity()
_grow_jit = jax.jit(_grow_impl, static_argnums=(2, 3))
_trajectory_jit = jax.jit(_trajectory_impl, static_argnums=(1, 2, 3))


def _check_arguments(genome, capacity, seed_edge):
    capacity = Capacity.of(capacity)
    if not isinstance(genome, jax.core.Tracer):
        genome = check_genome(genome)
        if genome[-1, 0] != SEED:
            # Written out as an extended genome with the default seed labels A, B, C, D, so
            # that plain and extended genomes of K labels share one compilation.
            genome = np.concatenate([genome, np.array([[SEED, 0, 1, 2, 3]], np.int32)])
    if isinstance(seed_edge, jax.core.Tracer) or not float(seed_edge) > 0:
        raise ValueError(f"seed_edge must be a positive Python float (metres), got {seed_edge!r}")
    return jnp.asarray(genome, jnp.int32), capacity, float(seed_edge)


def grow(genome, iterations, capacity=_DEFAULT_CAPACITY, seed_edge: float = SEED_EDGE) -> Grown:
    """Grow a body from the seed tetrahedron by `iterations` applications of the ruleset.

    Pure JAX and jit-compiled once per number of labels K, batch and `capacity` (a concrete
    plain genome is run as the extended genome with seed labels A, B, C, D, so the two kinds
    share one compilation); vmap it over genomes with `jax.vmap(grow, in_axes=(0, None, None))`.

    Args:
        genome: `i32[K, 5]` ruleset, or `i32[K + 1, 5]` with seed labels (see
            `softjax.lsystem.genome`). Checked when concrete.
        iterations: growth iterations, an int or traced `i32[]`, `0..capacity.max_iterations`
            (traced values are clipped to that range); changing it does not recompile.
        capacity: a `Capacity` (static) or an int `max_tets`.
        seed_edge: edge of the seed tetrahedron, metres (static).

    Returns:
        The `Grown` body, padded to `capacity`.

    Raises:
        ValueError: an invalid genome, capacity, seed edge or concrete iteration count.
    """
    genome, capacity, seed_edge = _check_arguments(genome, capacity, seed_edge)
    if not isinstance(iterations, jax.core.Tracer):
        value = np.asarray(iterations)
        if (value.ndim != 0 or value.dtype == bool or not np.issubdtype(value.dtype, np.integer)
                or not 0 <= int(value) <= capacity.max_iterations):
            raise ValueError(
                f"iterations must lie in 0..{capacity.max_iterations} "
                f"(capacity.max_iterations), got {iterations!r}"
            )
    return _grow_jit(genome, jnp.asarray(iterations, jnp.int32), capacity, seed_edge)


def trajectory(genome, iterations: int, capacity=_DEFAULT_CAPACITY,
               seed_edge: float = SEED_EDGE) -> Grown:
    """Every stage of a growth, from the seed (stage 0) to `iterations`.

    Args:
        genome: as for `grow`.
        iterations: the last stage, a Python int (static: it sets the output's length).
        capacity: a `Capacity` (static) or an int `max_tets`; its `max_iterations` only sizes
            `tets_per_iteration`.
        seed_edge: edge of the seed tetrahedron, metres (static).

    Returns:
        A `Grown` whose arrays have a leading axis of `iterations + 1` stages; stage `i`
        equals `grow(genome, i, capacity)`. Memory grows with the stages, so for large
        capacities prefer a few stages.

    Raises:
        ValueError: as for `grow`.
    """
    genome, capacity, seed_edge = _check_arguments(genome, capacity, seed_edge)
    if (not isinstance(iterations, int | np.integer) or isinstance(iterations, bool)
            or not 0 <= iterations <= capacity.max_iterations):
        raise ValueError(
            f"iterations must be a Python int in 0..{capacity.max_iterations}, got {iterations!r}"
        )
    return _trajectory_jit(genome, int(iterations), capacity, seed_edge)
