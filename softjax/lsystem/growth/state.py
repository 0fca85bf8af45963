"""The growth state of one body between iterations (`_State`): its seed (`_initial_state`),
and its heap with the relabels it carries into the next iteration written (`_relabelled`).

An iteration's relabels are written at the start of the next one (or by the result): written
at its end, XLA would copy the heap to order the reads before them.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from softjax.lsystem.genome import SEED
from softjax.lsystem.growth.bits import _bits, _pack
from softjax.lsystem.growth.heap import _layout
from softjax.lsystem.growth.spatial_hash import _insert, _lookup, _Space
from softjax.lsystem.spec import Capacity, seed_vertices

__all__ = ["_State", "_initial_state", "_relabelled"]


class _State(NamedTuple):
    """The growth state of one body between iterations."""

    heap: jax.Array  # i32[layout.size]: vertices, tets, face slots, spatial hash, scratch
    num_vertices: jax.Array
    num_tets: jax.Array
    num_exposed: jax.Array
    qpos: jax.Array  # i32[4T + 4]: a face slot's position in the latest iteration's queue
    relabel_at: jax.Array  # i32[F] heap places of relabels not yet written (junk: none)
    relabel_values: jax.Array  # i32[F]
    queue: jax.Array  # i32[F] face slots (4 * row + local face), front first
    num_queue: jax.Array
    overflowed: jax.Array
    tets_per_iteration: jax.Array
    iteration: jax.Array


def _initial_state(genome, cap: Capacity, space: _Space, seed_edge):
    i32 = jnp.int32
    layout = _layout(cap, space)
    seed = jnp.asarray(seed_vertices(seed_edge).astype(np.float32))
    extended = genome[-1, 0] == SEED
    seed_labels = jnp.where(extended, genome[-1, 1:5], jnp.arange(4, dtype=i32))
    heap = jnp.zeros(layout.size, i32)
    heap = heap.at[layout.table:layout.table + 8 * space.size].set(-1)
    heap = heap.at[layout.parents:layout.parents + 2 * cap.max_vertices].set(-1)
    heap = heap.at[layout.vertices:layout.vertices + 12].set(_bits(seed).reshape(-1))
    heap = heap.at[layout.tets:layout.tets + 4].set(jnp.arange(4, dtype=i32))
    heap = heap.at[layout.faces:layout.faces + 4].set(_pack(seed_labels, 0, True))
    _, window = _lookup(heap, layout, seed, space)
    at, values = _insert(heap, layout, seed, jnp.arange(4, dtype=i32), jnp.ones(4, bool),
                         window, space)
    heap = heap.at[at].set(values)
    return _State(
        heap=heap,
        num_vertices=i32(4),
        num_tets=i32(1),
        num_exposed=i32(4),
        qpos=jnp.zeros(4 * cap.max_tets + 4, i32),
        relabel_at=jnp.full(cap.max_faces, layout.junk, i32),
        relabel_values=jnp.zeros(cap.max_faces, i32),
        queue=jnp.zeros(cap.max_faces, i32).at[:4].set(jnp.arange(4, dtype=i32)),
        num_queue=i32(4),
        overflowed=jnp.bool_(False),
        tets_per_iteration=jnp.ones(cap.max_iterations + 1, i32),
        iteration=i32(0),
    )


def _relabelled(state):
    """The heap with the pending relabels written."""
    return state.heap.at[state.relabel_at].set(state.relabel_values, mode="promise_in_bounds")
