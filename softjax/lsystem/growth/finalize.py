"""The `Grown` result of a growth state: edges, exposed faces and hanging-node ties derived
from the heap's tets, face slots and parent edges (jittable), and the body placed on the
ground.

The iterations keep only what they need (tets, face slots, parents), so the rest of the
mesh is derived once, here, after the last iteration.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from softjax.lsystem.growth.bits import _exposed, _floats, _label, _rot
from softjax.lsystem.growth.heap import _layout
from softjax.lsystem.growth.spatial_hash import _Space
from softjax.lsystem.growth.state import _relabelled
from softjax.lsystem.spec import Capacity, Grown
from softjax.mesh.tetmesh import TET_EDGES, TET_FACES, TetMesh

__all__ = ["_finalize"]


def _face_vertices(tets, face_info, slots):
    """Vertex ids `(a, b, c)` of face slots, in their stored order: `i32[..., 3]`."""
    rows = tets[slots // 4]  # [..., 4]
    local = jnp.asarray(TET_FACES)[slots % 4]  # [..., 3], wound outward
    turn = (_rot(face_info[slots])[..., None] + jnp.arange(3)) % 3
    return jnp.take_along_axis(rows, jnp.take_along_axis(local, turn, axis=-1), axis=-1)


def _is_edge(edges, num_edges, lo, hi):
    """Whether each pair `(lo, hi)` (`lo < hi`) is one of the sorted `edges[:num_edges]`:
    a lexicographic binary search, `bool[n]`."""
    size = edges.shape[0]

    def halve(_, bounds):  # keep [first, last) around the first edge not below (lo, hi)
        first, last = bounds
        mid = (first + last) // 2
        e = edges[jnp.minimum(mid, size - 1)]
        below = (e[:, 0] < lo) | ((e[:, 0] == lo) & (e[:, 1] < hi))
        return jnp.where(below, mid + 1, first), jnp.where(below, last, mid)

    bounds = (jnp.zeros(lo.shape, jnp.int32), jnp.full(lo.shape, num_edges, jnp.int32))
    first, _ = jax.lax.fori_loop(0, int(np.ceil(np.log2(size + 1))), halve, bounds)
    e = edges[jnp.minimum(first, size - 1)]
    return (first < num_edges) & (e[:, 0] == lo) & (e[:, 1] == hi)


def _ties(parents, edges, edge_mask, cap: Capacity):
    """Hanging-node ties `(h, a, b)`, sorted by `(a, b)`: `h` was made (or reused) by a divide
    as the midpoint of `a` and `b`, and `(a, b)` is a live edge or, recursively, a half of a
    tied segment (see `softjax.lsystem.reference`). Returns (ties `i32[max_ties, 3]`, mask).

    A vertex is the midpoint of one segment, so each vertex is tied at most once and the
    ties fit `max_ties = max_vertices`.
    """
    a, b = parents[:, 0], parents[:, 1]
    made = a >= 0
    ia, ib = jnp.maximum(a, 0), jnp.maximum(b, 0)
    tied = made & _is_edge(edges, jnp.sum(edge_mask, dtype=jnp.int32), a, b)
    # (a, b) is a half of a tied segment when b is that segment's midpoint and a one of its
    # ends, or the other way round.
    a_in_b = (parents[ib, 0] == a) | (parents[ib, 1] == a)
    b_in_a = (parents[ia, 0] == b) | (parents[ia, 1] == b)

    def spread(state):
        tied, _ = state
        more = tied | (made & ((tied[ib] & a_in_b) | (tied[ia] & b_in_a)))
        return more, jnp.any(more != tied)

    tied, _ = jax.lax.while_loop(lambda s: s[1], spread, (tied, jnp.bool_(True)))
    h = jnp.arange(cap.max_vertices, dtype=jnp.int32)
    big = cap.max_vertices
    a, b, h = jax.lax.sort((jnp.where(tied, a, big), jnp.where(tied, b, big), h), num_keys=2)
    tie_mask = jnp.arange(cap.max_ties) < jnp.sum(tied)
    return jnp.where(tie_mask[:, None], jnp.stack([h, a, b], 1), 0), tie_mask


def _finalize(state, cap: Capacity, space: _Space) -> Grown:
    """Derive edges, exposed faces and ties (jittable) and place the body on the ground."""
    i32 = jnp.int32
    layout = _layout(cap, space)
    num_verts, num_tets, num_faces = cap.max_vertices, cap.max_tets, cap.max_faces
    heap = _relabelled(state)
    raw = _floats(heap[layout.vertices:layout.vertices + 3 * num_verts]).reshape(num_verts, 3)
    face_info = heap[layout.faces:layout.faces + 4 * num_tets]
    vertex_mask = jnp.arange(num_verts) < state.num_vertices
    tet_mask = jnp.arange(num_tets) < state.num_tets
    lowest = jnp.min(jnp.where(vertex_mask, raw[:, 2], jnp.inf))
    shift = jnp.array([0.0, 0.0, 1.0], jnp.float32) * lowest
    vertices = jnp.where(vertex_mask[:, None], raw - shift, 0.0)
    tets = jnp.where(tet_mask[:, None],
                     heap[layout.tets:layout.tets + 4 * num_tets].reshape(num_tets, 4), 0)

    # Unique edges (i < j), sorted lexicographically as TetMesh.build's.
    ends = tets[:, jnp.asarray(TET_EDGES)]  # [T, 6, 2]
    lo = jnp.where(tet_mask[:, None], jnp.min(ends, -1), num_verts).reshape(-1)
    hi = jnp.where(tet_mask[:, None], jnp.max(ends, -1), num_verts).reshape(-1)
    if (num_verts + 1) ** 2 < 2**31:  # one sort key is much faster than two
        key = jnp.sort(lo * (num_verts + 1) + hi)
        lo, hi = key // (num_verts + 1), key % (num_verts + 1)
    else:
        lo, hi = jax.lax.sort((lo, hi), num_keys=2)
    first = jnp.concatenate([jnp.array([True]), (lo[1:] != lo[:-1]) | (hi[1:] != hi[:-1])])
    first = first & (lo < num_verts)
    num_edges = jnp.sum(first, dtype=i32)
    at = jnp.where(first, jnp.cumsum(first) - 1, cap.max_edges)
    edges = jnp.zeros((cap.max_edges, 2), i32).at[at].set(jnp.stack([lo, hi], 1), mode="drop")
    edge_mask = jnp.arange(cap.max_edges) < num_edges

    # Exposed faces in slot order, wound outward, with their labels; the queue as indices.
    slots = jnp.arange(4 * num_tets, dtype=i32)
    exposed = _exposed(face_info) & (slots < 4 * state.num_tets)
    face_index = jnp.cumsum(exposed, dtype=i32) - 1
    at = jnp.where(exposed, face_index, num_faces)
    faces = jnp.zeros((num_faces, 3), i32).at[at].set(
        _face_vertices(tets, face_info, slots), mode="drop")
    face_labels = jnp.full(num_faces, -1, i32).at[at].set(_label(face_info), mode="drop")
    face_mask = jnp.arange(num_faces) < jnp.sum(exposed, dtype=i32)
    queue = jnp.where(jnp.arange(num_faces) < state.num_queue, face_index[state.queue], -1)

    parents = heap[layout.parents:layout.parents + 2 * num_verts].reshape(num_verts, 2)
    ties, tie_mask = _ties(jnp.where(vertex_mask[:, None], parents, -1), edges, edge_mask, cap)

    stages = jnp.arange(cap.max_iterations + 1)
    return Grown(
        mesh=TetMesh(vertices, tets, vertex_mask, tet_mask, edges, edge_mask, faces, face_mask,
                     ties, tie_mask),
        face_labels=face_labels,
        queue=queue,
        overflowed=state.overflowed,
        tets_per_iteration=jnp.where(stages > state.iteration, state.num_tets,
                                     state.tets_per_iteration),
    )
