"""What one step of an iteration's sequential loop reads and decides.

The loop's carry and constant tables, the next `_RUN` entries of the iteration's list with
their tets as the heap holds them, the geometry of growing on them or dividing the first one,
and the outcomes (grown, blocked, skipped; a divide applied or blocked). Nothing here writes:
the stages of `softjax.lsystem.growth.writes` turn these decisions into heap writes, and
`softjax.lsystem.growth.iteration` runs the loop.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from softjax.lsystem.genome import GROW
from softjax.lsystem.growth.bits import _exposed, _floats, _rot
from softjax.lsystem.growth.heap import _Layout, _rows
from softjax.lsystem.growth.spatial_hash import _Space
from softjax.lsystem.growth.tables import _BIG, _DIAGONAL_ENDS, _SUB_CHILD, _SUB_ROT, _SUB_SLOT
from softjax.lsystem.spec import DIAGONAL_TIE, Capacity
from softjax.mesh.tetmesh import TET_EDGES, TET_FACES

__all__ = ["_RUN", "_Carry", "_Cut", "_Divide", "_Entries", "_Grows", "_Tables",
           "_divide_geometry", "_divide_outcome", "_grow_geometry", "_grow_outcomes", "_more",
           "_new_vertex_ids", "_read_entries"]


_RUN = 6  # grow entries decided per step (a divide looks up 6 points anyway)
assert _RUN == len(TET_EDGES), "a step's lanes are a run's grows or a divide's edges"


def _norm(x):
    return jnp.sqrt(jnp.sum(x * x, axis=-1))


class _Tables(NamedTuple):
    """What an iteration's sequential loop reads and never changes. (They travel in the carry:
    a custom_vmap may not close over batched values.) `F` is `max_faces`, the queue length;
    the *list* is the iteration's grow and divide entries in queue order."""

    listed: jax.Array  # i32[F]: queue position of each list place (F - 1 past the end)
    entry: jax.Array  # i32[F, 3]: per queue position, its (face slot, label, op)
    num_listed: jax.Array  # i32[]
    next_grow: jax.Array  # i32[F + 1]: per list place, the first grow's place from it on
    qpos: jax.Array  # i32[4T + 4]: per face slot, its position in this iteration's queue
    ops: jax.Array  # i32[K]: the rules' operations
    labels: jax.Array  # i32[K, 4]: the rules' labels
    stamp: jax.Array  # i32[]: this iteration's mark (iteration + 1) on the scratch regions


class _Carry(NamedTuple):
    """The sequential loop's state between two steps."""

    tables: _Tables
    cursor: jax.Array  # i32[]: the list place of the next entry to decide
    heap: jax.Array  # i32[layout.size], without the pending writes
    num_tets: jax.Array  # i32[], counts after the pending writes
    num_vertices: jax.Array
    num_exposed: jax.Array
    num_items: jax.Array  # i32[]: items enqueued by the iteration so far
    pending: tuple[jax.Array, jax.Array]  # (at, values) i32[_NUM_WRITES]: the last step's


class _Entries(NamedTuple):
    """The next `_RUN` entries of the list (the lanes, axis `R`), and their tets as the heap
    holds them. A step either divides the first lane's tet or grows on a run of lanes."""

    active: jax.Array  # bool[]: the loop has work left (else the step changes nothing)
    position: jax.Array  # i32[R]: queue position
    slot: jax.Array  # i32[R]: face slot, 4 * row + local
    row: jax.Array  # i32[R]: tet row
    local: jax.Array  # i32[R]: local face index
    run: jax.Array  # i32[]: grow lanes before the first divide (0: the first lane divides)
    is_divide: jax.Array  # bool[]: run == 0
    tet: jax.Array  # i32[R, 4]: the row's vertices
    info: jax.Array  # i32[R, 4]: the row's face slots' packed info
    face_info: jax.Array  # i32[R]: the entry's own face slot's packed info
    divided_at: jax.Array  # i32[R]: queue position of the row's divide this iteration, or _BIG
    corners: jax.Array  # f32[R, 4, 3]: the row's vertex positions
    rule: jax.Array  # i32[R, 4]: the labels of the entry's rule


class _Grows(NamedTuple):
    """The outcome of growing on the run's lanes (axis `R`)."""

    grown: jax.Array  # bool[R]: a tet is built
    blocked: jax.Array  # bool[R]: fits, but a vertex is where the apex would go
    rank: jax.Array  # i32[R]: tets grown on earlier lanes
    count: jax.Array  # i32[]: tets grown


class _Cut(NamedTuple):
    """The geometry of dividing the first lane's tet."""

    midpoints: jax.Array  # f32[6, 3]: of its edges, in TET_EDGES order
    diagonal: jax.Array  # i32[]: the octahedron diagonal cut (see `_CHILDREN`)
    shortest: jax.Array  # f32[]: the children's shortest edge


class _Divide(NamedTuple):
    """The outcome of dividing the first lane's tet (meaningless unless `is_divide`)."""

    applied: jax.Array  # bool[]
    blocked: jax.Array  # bool[]: fits, but too small or a midpoint lands on a foreign vertex
    is_new: jax.Array  # bool[6]: per edge, no vertex at its midpoint yet
    num_new: jax.Array  # i32[]
    midpoint_ids: jax.Array  # i32[6]: per edge, the midpoint's vertex (found, or appended)
    edge_ends: jax.Array  # i32[6, 2]: per edge, its ends (lower first)
    exposed: jax.Array  # bool[4]: per parent face, exposed
    num_exposed: jax.Array  # i32[]
    num_enqueued: jax.Array  # i32[]: sub-faces enqueued (0 unless applied)
    child_rows: jax.Array  # i32[8]: the parent's row, then the 7 appended
    queue_pos: jax.Array  # i32[4]: per parent face, its position in this iteration's queue
    sub_child: jax.Array  # i32[4, 4]: per parent face and sub-face, the child it lands on
    sub_slot: jax.Array  # i32[4, 4]: ... that child's local face
    sub_rot: jax.Array  # i32[4, 4]: ... and that face's rotation


def _more(c: _Carry, cap: Capacity):
    return (c.cursor < c.tables.num_listed) & (c.num_tets < cap.max_tets)


def _read_entries(c: _Carry, cap: Capacity, layout: _Layout) -> _Entries:
    """The next `_RUN` list entries from the cursor, and their tets from the heap."""
    i32 = jnp.int32
    heap, tables, num_faces = c.heap, c.tables, cap.max_faces
    lanes = jnp.arange(_RUN, dtype=i32)
    position = tables.listed[jnp.minimum(c.cursor + lanes, num_faces - 1)]
    entry = tables.entry[position]  # [R, 3]: slot, label, op
    slot, label = entry[:, 0], entry[:, 1]
    row, local = slot // 4, slot % 4
    is_grow = (entry[:, 2] == GROW) & (c.cursor + lanes < tables.num_listed)
    run = jnp.sum(jnp.cumprod(is_grow.astype(i32)), dtype=i32)
    tet = _rows(heap, layout.tets + 4 * row, 4)
    info = _rows(heap, layout.faces + 4 * row, 4)
    # Marks are stamped with the iteration, so the scratch regions need no reset.
    mark = heap[layout.divided + row]
    divided_at = jnp.where(mark // (num_faces + 1) == tables.stamp, mark % (num_faces + 1), _BIG)
    return _Entries(
        active=_more(c, cap), position=position, slot=slot, row=row, local=local, run=run,
        is_divide=run == 0, tet=tet, info=info,
        face_info=jnp.take_along_axis(info, local[:, None], 1)[:, 0], divided_at=divided_at,
        corners=_floats(_rows(heap, layout.vertices + 3 * tet, 3)), rule=tables.labels[label])


def _grow_geometry(e: _Entries):
    """Per lane, the face `(a, b, c)` it would grow on (`i32[R, 3]`, wound outward) and the
    apex of that grow (`f32[R, 3]`)."""
    local = jnp.take_along_axis(jnp.asarray(TET_FACES)[e.local],
                                (_rot(e.face_info)[:, None] + jnp.arange(3)) % 3, axis=1)
    face = jnp.take_along_axis(e.tet, local, 1)
    pa, pb, pc = (jnp.take_along_axis(e.corners, local[:, j, None, None], 1)[:, 0]
                  for j in range(3))
    normal = jnp.cross(pb - pa, pc - pa)
    mean_edge = (_norm(pb - pa) + _norm(pc - pb) + _norm(pa - pc)) / 3
    apex = (pa + pb + pc) / 3 + normal * (np.sqrt(2.0 / 3.0) * mean_edge / _norm(normal))[:, None]
    return face, apex


def _divide_geometry(e: _Entries) -> _Cut:
    """Midpoints, cut diagonal and children's shortest edge of the first lane's tet."""
    corners = e.corners[0]
    end_a, end_b = corners[jnp.asarray(TET_EDGES[:, 0])], corners[jnp.asarray(TET_EDGES[:, 1])]
    ends = corners[jnp.asarray(_DIAGONAL_ENDS)]  # [3, 2, 2, 3]
    diag_len = _norm(ends[:, 0].sum(1) - ends[:, 1].sum(1)) / 2
    return _Cut(
        midpoints=(end_a + end_b) / 2,
        diagonal=jnp.argmax(diag_len <= jnp.min(diag_len) * (1 + DIAGONAL_TIE)),
        shortest=jnp.minimum(jnp.min(_norm(end_a - end_b)) / 2, jnp.min(diag_len)),
    )


def _grow_outcomes(c: _Carry, e: _Entries, apex, found, cap: Capacity, space: _Space) -> _Grows:
    """Grow outcomes in queue order: capacity first (skipped), then a vertex where the apex
    would go (blocked): an existing one (`found`, `i32[R]`), or an earlier apex of the run."""
    i32 = jnp.int32
    lanes = jnp.arange(_RUN, dtype=i32)
    valid = e.active & (lanes < e.run) & (e.divided_at > e.position)
    gap = apex[:, None, :] - apex[None, :, :]
    close = jnp.sum(gap * gap, -1) <= space.tolerance**2
    grown, blocked, count = [], [], i32(0)
    for j in range(_RUN):  # unrolled, scalar logic
        fits = ((c.num_tets + count < cap.max_tets) & (c.num_vertices + count < cap.max_vertices)
                & (c.num_exposed + 2 * count + 2 <= cap.max_faces))
        taken = found[j] >= 0
        for m in range(j):
            taken = taken | (grown[m] & close[j, m])
        grown.append(valid[j] & fits & ~taken)
        blocked.append(valid[j] & fits & taken)
        count = count + grown[j]
    grown, blocked = jnp.stack(grown), jnp.stack(blocked)
    return _Grows(grown=grown, blocked=blocked, rank=jnp.cumsum(grown) - grown,
                  count=jnp.sum(grown, dtype=i32))


def _divide_outcome(c: _Carry, e: _Entries, cut: _Cut, found, cap: Capacity, layout: _Layout,
                    min_edge) -> _Divide:
    """Whether the first lane's divide applies, given the vertices at its midpoints (`found`,
    `i32[6]`), and where its pieces go.

    A midpoint may reuse only the recorded midpoint of the same edge (a neighbour's hanging
    node); landing on any other vertex (another edge's midpoint, an apex: parts of the body
    that grew into each other) blocks the divide, as an apex on a vertex blocks a grow.
    """
    i32 = jnp.int32
    local_faces = jnp.arange(4, dtype=i32)  # [4]: a tet's local face indices
    nt, nv = c.num_tets, c.num_vertices
    parent, info = e.tet[0], e.info[0]
    valid = e.active & e.is_divide & (e.divided_at[0] > e.position[0])
    is_new = found < 0
    num_new = jnp.sum(is_new, dtype=i32)
    exposed = _exposed(info)
    num_exposed = jnp.sum(exposed, dtype=i32)
    fits = ((nt + 7 <= cap.max_tets) & (nv + num_new <= cap.max_vertices)
            & (c.num_exposed + 3 * num_exposed <= cap.max_faces))
    edge_ends = jnp.sort(parent[jnp.asarray(TET_EDGES)], axis=1)  # [6, 2]
    recorded = _rows(c.heap, layout.parents + 2 * jnp.maximum(found, 0), 2)  # [6, 2]
    foreign = jnp.any((found >= 0) & jnp.any(recorded != edge_ends, axis=1))
    applied = valid & fits & (cut.shortest >= min_edge) & ~foreign
    lookup = (cut.diagonal, local_faces[:, None], _rot(info)[:, None], local_faces[None, :])
    return _Divide(
        applied=applied,
        blocked=valid & fits & ((cut.shortest < min_edge) | foreign),
        is_new=is_new, num_new=num_new,
        midpoint_ids=jnp.where(is_new, nv + jnp.cumsum(is_new) - 1, found),
        edge_ends=edge_ends, exposed=exposed, num_exposed=num_exposed,
        num_enqueued=jnp.where(applied, 4 * num_exposed, 0),
        child_rows=jnp.concatenate([e.row[0][None], nt + jnp.arange(7, dtype=i32)]),
        queue_pos=c.tables.qpos[4 * e.row[0] + local_faces],
        sub_child=jnp.asarray(_SUB_CHILD)[lookup], sub_slot=jnp.asarray(_SUB_SLOT)[lookup],
        sub_rot=jnp.asarray(_SUB_ROT)[lookup],
    )


def _new_vertex_ids(c: _Carry, e: _Entries, grows: _Grows, divide: _Divide):
    """Per lane, the vertex it appends, or -1: a grown apex, or a divide's new midpoints (in
    edge order): `i32[R]`."""
    midpoints = jnp.where(divide.applied & divide.is_new, divide.midpoint_ids, -1)
    apexes = jnp.where(grows.grown, c.num_vertices + grows.rank, -1)
    return jnp.where(e.is_divide, midpoints, apexes)
