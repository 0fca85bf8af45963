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
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from softjax.lsystem.genome import GROW, RELABEL, SEED, check_genome
from softjax.lsystem.spec import (
    DIAGONAL_TIE,
    MERGE_TOLERANCE,
    MIN_EDGE,
    SEED_EDGE,
    Capacity,
    Grown,
    seed_vertices,
)
from softjax.mesh.tetmesh import TET_EDGES, TET_FACES, TetMesh

# -------------------------------------------------------------------- static tables
# Local points of a divide: the parent's vertices 0..3, then the midpoints of its edges in
# TET_EDGES order (4 = m01, 5 = m02, 6 = m03, 7 = m12, 8 = m13, 9 = m23).
_MID = np.zeros((4, 4), dtype=np.int32)
for _e, (_i, _j) in enumerate(TET_EDGES):
    _MID[_i, _j] = _MID[_j, _i] = 4 + _e

# Children of a divide for each cut diagonal d (0: m01-m23, 1: m02-m13, 2: m03-m12): the
# corners at vertices 0..3, then the four octahedron pieces around the diagonal, each
# positively oriented (checked on the unit tet; orientation is affine invariant).
_CHILDREN = np.array(
    [
        [[0, 4, 5, 6], [4, 1, 7, 8], [5, 7, 2, 9], [6, 8, 9, 3],
         [4, 9, 5, 6], [4, 9, 6, 8], [4, 9, 8, 7], [4, 9, 7, 5]],
        [[0, 4, 5, 6], [4, 1, 7, 8], [5, 7, 2, 9], [6, 8, 9, 3],
         [5, 8, 6, 4], [5, 8, 9, 6], [5, 8, 7, 9], [5, 8, 4, 7]],
        [[0, 4, 5, 6], [4, 1, 7, 8], [5, 7, 2, 9], [6, 8, 9, 3],
         [6, 7, 4, 5], [6, 7, 5, 9], [6, 7, 9, 8], [6, 7, 8, 4]],
    ],
    dtype=np.int32,
)
_DIAGONAL_ENDS = np.array([[[0, 1], [2, 3]], [[0, 2], [1, 3]], [[0, 3], [1, 2]]], np.int32)


def _subface_tables():
    """Where each sub-face of a divided tet lands: for diagonal d, parent face k stored with
    rotation r and sub-face s (in the order (a, mab, mca), (b, mbc, mab), (c, mca, mbc),
    (mab, mbc, mca) of the face's (a, b, c)), the child, its local face and that face's
    rotation (which of the child's outward-wound vertices is the sub-face's first)."""
    child = np.zeros((3, 4, 3, 4), np.int32)
    slot = np.zeros((3, 4, 3, 4), np.int32)
    rotation = np.zeros((3, 4, 3, 4), np.int32)
    for d in range(3):
        faces = {}
        for c, tet in enumerate(_CHILDREN[d]):
            for j in range(4):
                outward = tuple(tet[TET_FACES[j]].tolist())
                faces[frozenset(outward)] = (c, j, outward)
        for k in range(4):
            for r in range(3):
                a, b, c3 = np.roll(TET_FACES[k], -r).tolist()
                mab, mbc, mca = _MID[a, b], _MID[b, c3], _MID[c3, a]
                subs = [(a, mab, mca), (b, mbc, mab), (c3, mca, mbc), (mab, mbc, mca)]
                for s, sub in enumerate(subs):
                    cc, j, outward = faces[frozenset(sub)]
                    rot = outward.index(sub[0])
                    assert np.roll(outward, -rot).tolist() == list(sub), "sub-face not outward"
                    child[d, k, r, s], slot[d, k, r, s], rotation[d, k, r, s] = cc, j, rot
    return child, slot, rotation


_SUB_CHILD, _SUB_SLOT, _SUB_ROT = _subface_tables()
# The 2x2x2 block of spatial-hash cells around a point.
_BLOCK = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], np.int32)
_HASH_PRIMES = np.array([73856093, 19349663, 83492791], np.int32)
_WINDOW = 4  # hash rows read per probe step
_BIG = np.int32(2**30)


# -------------------------------------------------------------------- spatial hash
class _Space:
    """Static parameters of the spatial hash: cell size, tolerance, table size.

    The table has `size` rows `(cell x, y, z, vertex, position x, y, z, 0)` (the position's
    float bits; vertex -1 when empty), with linear probing; nothing is ever removed, so a
    cell's entries all lie on its probe sequence before the first empty row. A vertex is
    stored in the cell `floor(p / cell)`; the 2x2x2 block of cells
    `floor(p / cell - 1/2) + {0, 1}^3` around a query point covers its tolerance ball (cell =
    4 x tolerance) and contains the query's own storage cell.
    """

    def __init__(self, capacity: Capacity, seed_edge: float):
        self.tolerance = np.float32(MERGE_TOLERANCE * seed_edge)
        self.cell = np.float32(4 * MERGE_TOLERANCE * seed_edge)
        self.size = 1 << int(np.ceil(np.log2(8 * capacity.max_vertices)))  # load <= 1/8


@dataclasses.dataclass(frozen=True)
class _Layout:
    """Where each array lives in the heap, one flat `i32` array holding everything the
    sequential step writes (vertex positions as float bits); all fields are offsets into it
    except `size`. Built by `_layout`.

    One array means one scatter a step, and XLA never has to copy an array to order a read of
    it before a write to another. The last element, `junk`, takes the writes that must not
    happen.
    """

    vertices: int  # 3 per vertex: position bits
    parents: int  # 2 per vertex: the edge (lower end first) a midpoint halves, else -1 -1
    tets: int  # 4 per tet row: its vertices
    faces: int  # 4 per tet row: its face slots' packed info (`_pack`)
    table: int  # 8 per spatial-hash row (see `_Space`)
    divided: int  # 1 per tet row: `stamp * (max_faces + 1) + position` of its divide
    outcome: int  # 1 per queue position: `stamp * 4 + 1` applied, `+ 2` blocked
    items: int  # 2 per enqueued item: (face slot, queue position of the entry it came from)
    junk: int
    size: int


def _layout(cap: Capacity, space: _Space) -> _Layout:
    """The heap layout for `cap` and `space`, regions in field order."""
    vertices = 0
    parents = vertices + 3 * cap.max_vertices
    tets = parents + 2 * cap.max_vertices
    faces = tets + 4 * cap.max_tets
    table = faces + 4 * cap.max_tets
    divided = table + 8 * space.size
    outcome = divided + cap.max_tets
    items = outcome + cap.max_faces
    junk = items + 2 * cap.max_faces
    return _Layout(vertices=vertices, parents=parents, tets=tets, faces=faces, table=table,
                   divided=divided, outcome=outcome, items=items, junk=junk, size=junk + 1)


def _hash(cells, size):
    h = cells * jnp.asarray(_HASH_PRIMES)
    return (h[..., 0] ^ h[..., 1] ^ h[..., 2]) & (size - 1)


def _rows(heap, starts, width):
    """`heap[starts[..., None] + arange(width)]`, gathered as contiguous slices (much faster
    than element by element): `i32[..., width]`."""
    flat = starts.reshape(-1)
    out = jax.vmap(lambda a: jax.lax.dynamic_slice(heap, (a,), (width,)))(flat)
    return out.reshape(starts.shape + (width,))


def _probe(heap, layout, cells, start, step, size):
    """Rows of probe window `step` for cells `[..., 3]` (hashes `start`): (rows, entries)."""
    rows = (start[..., None] + step * _WINDOW + jnp.arange(_WINDOW)) & (size - 1)
    return rows, _rows(heap, layout.table + 8 * rows, 8)  # [.., W], [.., W, 8]


def _match(entries, cells, points, done, tolerance):
    """Lowest vertex within tolerance among a window's entries of the cell (before its first
    empty row), and whether the window holds an empty row (the cell's sequence ends)."""
    vert = entries[..., 3]
    empty = vert < 0
    before_empty = jnp.cumsum(empty, axis=-1) == 0
    same = jnp.all(entries[..., :3] == cells[..., None, :], axis=-1)
    stored = jax.lax.bitcast_convert_type(entries[..., 4:7], jnp.float32)
    delta = [stored[..., j] - points[:, None, None, j] for j in range(3)]
    near = delta[0] * delta[0] + delta[1] * delta[1] + delta[2] * delta[2]
    hit = before_empty & same & ~done[..., None] & (near <= tolerance**2)
    return jnp.min(jnp.where(hit, vert, _BIG), axis=-1), jnp.any(empty, axis=-1)


def _lookup(heap, layout, points, space: _Space):
    """For points `f32[n, 3]`: the lowest vertex within tolerance of each, or -1 (`i32[n]`);
    also the first window of each point's block cells, for `_insert`."""
    cells = jnp.floor(points / space.cell - 0.5).astype(jnp.int32)[:, None, :] + _BLOCK
    start = _hash(cells, space.size)  # [n, 8]
    # Materialise the hashes (an identity scatter cannot be fused into the gather below):
    # otherwise XLA recomputes the points for every gathered element.
    flat = start.reshape(-1)
    start = jnp.zeros_like(flat).at[jnp.arange(flat.shape[0])].set(
        flat, unique_indices=True).reshape(start.shape)
    rows, entries = _probe(heap, layout, cells, start, 0, space.size)
    best, done = _match(entries, cells, points, jnp.zeros(start.shape, bool), space.tolerance)

    def further(state):  # rarely taken: a probe sequence longer than one window
        step, best, done = state
        _, entries = _probe(heap, layout, cells, start, step, space.size)
        found, ends = _match(entries, cells, points, done, space.tolerance)
        return step + 1, jnp.minimum(best, found), done | ends

    _, best, _ = jax.lax.while_loop(lambda s: ~jnp.all(s[2]), further, (1, best, done))
    best = jnp.min(best, axis=-1)
    return jnp.where(best == _BIG, -1, best), (rows, entries)


def _insert(heap, layout, points, vertices, active, window, space: _Space):
    """Heap writes inserting `vertices` `i32[n]` at `points` where `active`, given
    `_lookup`'s `window`: (indices `i32[n, 8]`, values `i32[n, 8]`).

    A point's storage cell is one of its block cells, so its first free row is usually in
    the window already read; rows chosen by earlier points of the same call are not free.
    """
    rows, entries = window
    n = points.shape[0]
    cells = jnp.floor(points / space.cell).astype(jnp.int32)
    offset = cells - jnp.floor(points / space.cell - 0.5).astype(jnp.int32)  # in {0, 1}^3
    block = offset[:, 0] * 4 + offset[:, 1] * 2 + offset[:, 2]
    rows = rows[jnp.arange(n), block]  # [n, W]
    empty = entries[jnp.arange(n), block][..., 3] < 0
    chosen = []
    for e in range(n):  # unrolled: a handful of tiny ops
        free = empty[e]
        for taken in chosen:
            free = free & (rows[e] != taken)
        chosen.append(jnp.where(active[e] & jnp.any(free), rows[e][jnp.argmax(free)],
                                jnp.where(active[e], -1, space.size)))
    chosen = jnp.stack(chosen)
    start = _hash(cells, space.size)

    def further(chosen):  # rarely taken: no free row in the window
        e = jnp.argmax(chosen < 0)

        def probe(state):
            step, _ = state
            rows = (start[e] + step * _WINDOW + jnp.arange(_WINDOW)) & (space.size - 1)
            free = (heap[layout.table + 8 * rows + 3] < 0) & ~jnp.any(
                rows[:, None] == chosen[None, :], axis=1)
            return step + 1, jnp.where(jnp.any(free), rows[jnp.argmax(free)], -1)

        _, row = jax.lax.while_loop(lambda s: s[1] < 0, probe, (0, -1))
        return chosen.at[e].set(row)

    chosen = jax.lax.while_loop(lambda c: jnp.any(c < 0), further, chosen)
    bits = jax.lax.bitcast_convert_type(points.astype(jnp.float32), jnp.int32)
    values = jnp.concatenate([cells, vertices[:, None], bits, jnp.zeros((n, 1), jnp.int32)], 1)
    at = jnp.where((chosen < space.size)[:, None], layout.table + 8 * chosen[:, None]
                   + jnp.arange(8), layout.junk)
    return at, values


# -------------------------------------------------------------------- growth state
# A face slot's packed info: label (bits 0-7), rotation (bits 8-9), exposed (bit 10). The
# rotation says which vertex is the face's `a`: its (a, b, c) is TET_FACES[k] rotated by it.
_ROT_SHIFT, _EXPOSED = 8, 1 << 10
_RUN = 6  # grow entries decided per step (a divide looks up 6 points anyway)
assert _RUN == len(TET_EDGES), "a step's lanes are a run's grows or a divide's edges"


def _pack(label, rot, exposed):
    return label | (rot << _ROT_SHIFT) | jnp.where(exposed, _EXPOSED, 0)


def _label(info):
    return info & 0xFF


def _rot(info):
    return (info >> _ROT_SHIFT) & 3


def _exposed(info):
    return (info & _EXPOSED) != 0


def _bits(x):
    return jax.lax.bitcast_convert_type(x.astype(jnp.float32), jnp.int32)


def _floats(x):
    return jax.lax.bitcast_convert_type(x, jnp.float32)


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


def _norm(x):
    return jnp.sqrt(jnp.sum(x * x, axis=-1))


def _exclusive_cumsum(x):
    return jnp.cumsum(x, axis=-1) - x


# -------------------------------------------------------------------- one iteration
def _masked_while(more, step, carry):
    """`lax.while_loop(more, step, carry)` for a `step` that is a no-op where `more` is false.

    Under `vmap`, a while loop whose predicate differs across the batch selects between the
    old and new carry of every member at every step, an O(carry) copy. `step` here masks its
    own writes, so the batched loop can simply run the vmapped step while any member has
    work left.
    """

    @jax.custom_batching.custom_vmap
    def run(carry):
        return jax.lax.while_loop(more, step, carry)

    @run.def_vmap
    def run_batched(axis_size, in_batched, carry):
        (batched,) = in_batched
        carry = jax.tree.map(
            lambda x, b: x if b else jnp.broadcast_to(x, (axis_size,) + jnp.shape(x)),
            carry, batched)
        out = jax.lax.while_loop(lambda c: jnp.any(jax.vmap(more)(c)), jax.vmap(step), carry)
        return out, jax.tree.map(lambda _: True, out)

    return run(carry)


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


def _apply(c: _Carry) -> _Carry:
    """Write the heap changes decided by the previous step.

    The step is software-pipelined: it first writes what the previous step decided, then
    reads the updated heap to decide the next entry's writes. Written the natural way (read,
    decide, write), XLA cannot always order the reads before the in-place write and copies
    the whole heap every step.
    """
    at, values = c.pending
    return c._replace(heap=c.heap.at[at].set(values, mode="promise_in_bounds"))


def _no_writes(layout: _Layout):
    """A step's worth of writes that change nothing (all to junk)."""
    i32 = jnp.int32
    return jnp.full(_NUM_WRITES, layout.junk, i32), jnp.zeros(_NUM_WRITES, i32)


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


_WRITE_STAGES = []  # the `_*_writes` stages, in the order a step concatenates their writes


def _writes(*shape):
    """Declare a stage returning heap writes `(at, values)`, both `i32[*shape]` (`at` junk
    where nothing is written): it is registered in `_WRITE_STAGES`, whose shapes give
    `_NUM_WRITES`, and its result's shapes are checked when traced."""

    def declare(stage):
        @functools.wraps(stage)
        def checked(*args):
            at, values = stage(*args)
            assert at.shape == values.shape == shape, (stage.__name__, at.shape, values.shape)
            return at, values

        checked.shape = shape
        _WRITE_STAGES.append(checked)
        return checked

    return declare


@_writes(_RUN, 3)
def _vertex_writes(new_ids, points, layout: _Layout):
    """The new vertices' positions: `[R, 3]`."""
    at = jnp.where(new_ids[:, None] >= 0, layout.vertices + 3 * new_ids[:, None] + jnp.arange(3),
                   layout.junk)
    return at, _bits(points)


@_writes(len(TET_EDGES), 2)
def _parent_writes(divide: _Divide, layout: _Layout):
    """A divide records each midpoint's parent edge (new or reused), for the ties: `[6, 2]`."""
    at = jnp.where(divide.applied, layout.parents + 2 * divide.midpoint_ids[:, None]
                   + jnp.arange(2), layout.junk)
    return at, divide.edge_ends


@_writes(_RUN, 8)
def _table_writes(heap, new_ids, points, window, layout: _Layout, space: _Space):
    """The new vertices' spatial-hash rows: `[R, 8]`."""
    return _insert(heap, layout, points, jnp.maximum(new_ids, 0), new_ids >= 0, window, space)


@_writes(8, 4)
def _tet_writes(c: _Carry, e: _Entries, grows: _Grows, divide: _Divide, cut: _Cut, face,
                layout: _Layout):
    """Tets, `[8, 4]`: a divide's first child takes the parent's row, the other 7 are
    appended; grown tets `(a, b, c, apex)` are appended (and the last 2 rows unused)."""
    i32 = jnp.int32
    nt = c.num_tets
    local_points = jnp.concatenate([e.tet[0], divide.midpoint_ids])  # [10]: see `_MID`
    children = local_points[jnp.asarray(_CHILDREN)[cut.diagonal]]
    grow_rows = jnp.concatenate([jnp.where(grows.grown, nt + grows.rank, -1), jnp.full(2, -1, i32)])
    rows = jnp.where(e.is_divide, jnp.where(divide.applied, divide.child_rows, -1), grow_rows)
    grow_tets = jnp.concatenate([jnp.concatenate([face, (c.num_vertices + grows.rank)[:, None]], 1),
                                 jnp.zeros((2, 4), i32)])
    at = jnp.where(rows[:, None] >= 0, layout.tets + 4 * rows[:, None] + jnp.arange(4, dtype=i32),
                   layout.junk)
    return at, jnp.where(e.is_divide, children, grow_tets)


@_writes(33)
def _face_writes(c: _Carry, e: _Entries, grows: _Grows, divide: _Divide, layout: _Layout):
    """Face slots, `[33]`. A divide: its 8 children's 32 slots, where each exposed parent
    face's 4 sub-faces are exposed, with the rule's labels on the divided face and the current
    label on the others (relabelled if their entry came earlier), and every other slot is
    interior. A grow: the grown tet's 4 slots and the face it grew on, now interior (5 per
    lane)."""
    i32 = jnp.int32
    local_faces = jnp.arange(4, dtype=i32)  # [4]: a tet's local face indices
    tables = c.tables
    info = e.info[0]
    label = _label(info)
    relabelled = (divide.queue_pos < e.position[0]) & (tables.ops[label] == RELABEL)
    current = jnp.where(relabelled, tables.labels[label, 0], label)
    divided_face = (local_faces == e.local[0])[:, None]
    sub_labels = jnp.where(divided_face, e.rule[0][None, :], current[:, None])  # [4, 4]
    child_slot = jnp.where(divide.exposed[:, None], divide.sub_child * 4 + divide.sub_slot, 32)
    divide_info = jnp.zeros(33, i32).at[child_slot].set(_pack(sub_labels, divide.sub_rot, True))
    divide_slots = jnp.concatenate([(divide.child_rows[:, None] * 4 + local_faces).reshape(32),
                                    jnp.zeros(1, i32)])
    divide_ok = jnp.concatenate([jnp.full(32, True), jnp.zeros(1, bool)]) & divide.applied
    # A grown tet's slots: (b, c, apex) Y, (c, a, apex) Z [local (a, apex, c), rotated by
    # 2], (a, b, apex) X, the base, interior; and the face it grew on becomes interior.
    rule = e.rule
    grow_info = jnp.stack([_pack(rule[:, 1], 0, True), _pack(rule[:, 2], 2, True),
                           _pack(rule[:, 0], 0, True), jnp.zeros(_RUN, i32),
                           e.face_info & ~_EXPOSED], 1)  # [R, 5]
    grow_slots = jnp.concatenate([4 * (c.num_tets + grows.rank)[:, None] + local_faces,
                                  e.slot[:, None]], 1)  # [R, 5]
    pad = jnp.zeros(33 - 5 * _RUN, i32)
    ok = jnp.where(e.is_divide, divide_ok, jnp.concatenate(
        [jnp.broadcast_to(grows.grown[:, None], (_RUN, 5)).reshape(-1), pad > 0]))
    at = jnp.where(ok, layout.faces + jnp.where(
        e.is_divide, divide_slots, jnp.concatenate([grow_slots.reshape(-1), pad])), layout.junk)
    return at, jnp.where(e.is_divide, divide_info, jnp.concatenate([grow_info.reshape(-1), pad]))


@_writes(3 * _RUN, 2)
def _item_writes(c: _Carry, e: _Entries, grows: _Grows, divide: _Divide, cap: Capacity,
                 layout: _Layout):
    """Enqueued items `(face slot, entry position)`, `[3R, 2]`: a divide's sub-faces of the
    divided face, then of the other exposed faces in queue order (those still waiting this
    iteration first, then those already re-enqueued); a grow's faces X, Y, Z per lane."""
    i32 = jnp.int32
    local_faces = jnp.arange(4, dtype=i32)  # [4]: a tet's local face indices
    p, qpos = e.position[0], divide.queue_pos
    key = jnp.where(qpos < p, qpos + cap.max_faces, qpos)
    key = jnp.where(divide.exposed, key, _BIG).at[e.local[0]].set(-1)
    earlier = (key[None, :] < key[:, None]) | (
        (key[None, :] == key[:, None]) & (local_faces[None, :] < local_faces[:, None]))
    order = jnp.sum(earlier, 1)  # [4]: per parent face, its rank in the enqueue order
    divide_items = jnp.zeros(3 * _RUN, i32).at[(order[:, None] * 4 + local_faces).reshape(16)].set(
        (4 * divide.child_rows[divide.sub_child] + divide.sub_slot).reshape(16))
    rank = grows.rank
    grow_items = (4 * (c.num_tets + rank)[:, None] + jnp.array([2, 0, 1], i32)).reshape(-1)
    grow_pos = (3 * rank[:, None] + jnp.arange(3)).reshape(-1)
    grow_ok = jnp.broadcast_to(grows.grown[:, None], (_RUN, 3)).reshape(-1)
    item_lanes = jnp.arange(3 * _RUN)
    item_pos = c.num_items + jnp.where(e.is_divide, item_lanes, grow_pos)
    ok = jnp.where(e.is_divide, item_lanes < divide.num_enqueued, grow_ok)
    entry = jnp.where(e.is_divide, p, jnp.repeat(e.position, 3))
    at = jnp.where(ok[:, None], layout.items + 2 * item_pos[:, None] + jnp.arange(2), layout.junk)
    return at, jnp.stack([jnp.where(e.is_divide, divide_items, grow_items), entry], 1)


@_writes(_RUN + 1)
def _outcome_writes(c: _Carry, e: _Entries, grows: _Grows, divide: _Divide, cap: Capacity,
                    layout: _Layout):
    """Each decided lane's outcome (1 applied, 2 blocked), then an applied divide's mark on
    its tet: `[R + 1]`."""
    stamp = c.tables.stamp
    lanes = jnp.arange(_RUN)
    decided = jnp.where(e.is_divide, (lanes == 0) & (divide.applied | divide.blocked),
                        grows.grown | grows.blocked)
    outcome = jnp.where(e.is_divide, jnp.where(divide.applied, 1, 2), jnp.where(grows.grown, 1, 2))
    at = jnp.concatenate([jnp.where(decided, layout.outcome + e.position, layout.junk),
                          jnp.where(divide.applied, layout.divided + e.row[0], layout.junk)[None]])
    values = jnp.concatenate([stamp * 4 + outcome,
                              (stamp * (cap.max_faces + 1) + e.position[0])[None]])
    return at, values


_NUM_WRITES = sum(math.prod(stage.shape) for stage in _WRITE_STAGES)  # per step


def _concatenate(writes):
    """The write stages' `(at, values)` pairs as one flat pair `i32[_NUM_WRITES]`, in order."""
    at = jnp.concatenate([at.reshape(-1) for at, _ in writes])
    values = jnp.concatenate([values.reshape(-1) for _, values in writes])
    assert at.shape == (_NUM_WRITES,), "every write stage, once each"
    return at, values


def _step(c: _Carry, cap: Capacity, space: _Space, layout: _Layout, min_edge) -> _Carry:
    """Write the previous step's changes, then decide the next divide entry's, or the next
    run of up to `_RUN` grow entries' (a no-op once the iteration's loop is done)."""
    c = _apply(c)
    e = _read_entries(c, cap, layout)
    face, apex = _grow_geometry(e)
    cut = _divide_geometry(e)
    points = jnp.where(e.is_divide, cut.midpoints, apex)  # [R, 3]: a divide's lanes are edges
    found, window = _lookup(c.heap, layout, points, space)
    grows = _grow_outcomes(c, e, apex, found, cap, space)
    divide = _divide_outcome(c, e, cut, found, cap, layout, min_edge)
    new_ids = _new_vertex_ids(c, e, grows, divide)
    pending = _concatenate([
        _vertex_writes(new_ids, points, layout),
        _parent_writes(divide, layout),
        _table_writes(c.heap, new_ids, points, window, layout, space),
        _tet_writes(c, e, grows, divide, cut, face, layout),
        _face_writes(c, e, grows, divide, layout),
        _item_writes(c, e, grows, divide, cap, layout),
        _outcome_writes(c, e, grows, divide, cap, layout),
    ])

    added_tets = jnp.where(e.is_divide, 7 * divide.applied, grows.count)
    cursor = c.cursor + jnp.where(e.is_divide, 1, e.run)
    # Fewer than 7 free tets: no divide can apply, go straight to the next grow.
    cursor = jnp.where(cap.max_tets - c.num_tets - added_tets < 7, c.tables.next_grow[cursor],
                       cursor)
    return c._replace(
        pending=pending,
        cursor=jnp.where(e.active, cursor, c.cursor),
        num_tets=c.num_tets + added_tets,
        num_vertices=c.num_vertices + jnp.where(e.is_divide, divide.num_new * divide.applied,
                                                grows.count),
        num_exposed=c.num_exposed + jnp.where(e.is_divide, 3 * divide.num_exposed * divide.applied,
                                              2 * grows.count),
        num_items=c.num_items + jnp.where(e.is_divide, divide.num_enqueued, 3 * grows.count),
    )


def _tables(state: _State, label, op, ops, labels, cap: Capacity) -> _Tables:
    """The iteration's list of grow and divide entries and its other constants, given each
    queue position's current label and op (`i32[F]`, op -1 past the queue)."""
    i32 = jnp.int32
    num_faces = cap.max_faces
    pos = jnp.arange(num_faces, dtype=i32)
    in_queue = pos < state.num_queue
    is_listed = in_queue & (op > RELABEL)
    num_listed = jnp.sum(is_listed, dtype=i32)
    listed = jnp.full(num_faces, num_faces - 1, i32).at[
        jnp.where(is_listed, jnp.cumsum(is_listed) - 1, num_faces)].set(pos, mode="drop")
    listed_grow = (pos < num_listed) & (op[listed] == GROW)
    next_grow = jax.lax.cummin(jnp.where(listed_grow, pos, num_listed), reverse=True)
    return _Tables(
        listed=listed, entry=jnp.stack([state.queue, label, op], 1), num_listed=num_listed,
        next_grow=jnp.concatenate([next_grow, num_listed[None]]),
        qpos=state.qpos.at[jnp.where(in_queue, state.queue, 4 * cap.max_tets)].set(
            pos, mode="drop"),
        ops=ops, labels=labels, stamp=state.iteration + 1)


def _sequential(state: _State, heap, tables: _Tables, cap: Capacity, space: _Space,
                layout: _Layout, min_edge) -> _Carry:
    """Decide and write the list's entries in order, one `_step` each; returns the final
    carry with every write applied."""
    step = lambda c: _step(c, cap, space, layout, min_edge)
    carry = _Carry(
        tables=tables,
        cursor=jnp.where(cap.max_tets - state.num_tets < 7, tables.next_grow[0], 0),
        heap=heap, num_tets=state.num_tets, num_vertices=state.num_vertices,
        num_exposed=state.num_exposed, num_items=jnp.int32(0), pending=_no_writes(layout))
    return _apply(_masked_while(lambda c: _more(c, cap), step, carry))


def _requeue(state: _State, tables: _Tables, c: _Carry, label, op, cap: Capacity,
             layout: _Layout) -> _State:
    """The state after the loop ended in `c`: the next queue, assembled with prefix sums, and the
    relabels to write.

    Every entry whose face survived the iteration and was not consumed passes through:
    relabelled, or unchanged (skipped or blocked); a consumed entry gives its new faces.
    """
    i32 = jnp.int32
    num_faces = cap.max_faces
    heap, stamp = c.heap, tables.stamp
    pos = jnp.arange(num_faces, dtype=i32)
    in_queue = pos < state.num_queue
    slot = state.queue
    marks = heap[layout.divided + slot // 4]
    divided_at = jnp.where(marks // (num_faces + 1) == stamp, marks % (num_faces + 1), _BIG)
    valid = in_queue & (divided_at >= pos)
    outcome = heap[layout.outcome:layout.outcome + num_faces]
    outcome = jnp.where(outcome // 4 == stamp, outcome % 4, 0)
    applied = outcome == 1
    passes = in_queue & (divided_at == _BIG) & ~applied
    skipped = valid & (op > RELABEL) & ~applied & (outcome != 2)
    # (The relabels are written at the start of the next iteration, or by `_finalize`:
    # written now, XLA would copy the heap to read the items below first.)
    info = heap[layout.faces + slot]
    new_label = jnp.where(op == RELABEL, tables.labels[label, 0], label)

    items = heap[layout.items:layout.items + 2 * num_faces].reshape(num_faces, 2)
    item_slot, item_entry = items[:, 0], items[:, 1]
    is_item = pos < c.num_items
    per_entry = jnp.zeros(num_faces, i32).at[jnp.where(is_item, item_entry, num_faces)].add(
        1, mode="drop")
    before = _exclusive_cumsum(jnp.stack([passes.astype(i32), per_entry]))
    passes_before, items_before = before[0], before[1]
    queue = jnp.zeros(num_faces, i32)
    queue = queue.at[jnp.where(passes, passes_before + items_before, num_faces)].set(
        slot, mode="drop")
    queue = queue.at[jnp.where(is_item, pos + passes_before[item_entry], num_faces)].set(
        item_slot, mode="drop")
    return state._replace(
        heap=heap, num_vertices=c.num_vertices, num_tets=c.num_tets,
        num_exposed=c.num_exposed, qpos=tables.qpos, queue=queue,
        relabel_at=jnp.where(passes, layout.faces + slot, layout.junk),
        relabel_values=(info & ~0xFF) | new_label,
        num_queue=jnp.sum(passes, dtype=i32) + c.num_items,
        overflowed=state.overflowed | jnp.any(skipped),
    )


def _full_iteration(state, ops, labels, cap: Capacity, space: _Space, min_edge):
    """Process the queue as it stood at the start of the iteration, front to back."""
    layout = _layout(cap, space)
    heap = _relabelled(state)
    in_queue = jnp.arange(cap.max_faces, dtype=jnp.int32) < state.num_queue
    label = _label(heap[layout.faces + state.queue])
    op = jnp.where(in_queue, ops[label], -1)
    tables = _tables(state, label, op, ops, labels, cap)
    end = _sequential(state, heap, tables, cap, space, layout, min_edge)
    return _requeue(state, tables, end, label, op, cap, layout)


def _light_iteration(state, ops, labels, cap: Capacity, space: _Space):
    """The iteration of a body with no room for another tet: relabel entries relabel, the
    others are skipped in place, and the queue keeps its order."""
    layout = _layout(cap, space)
    in_queue = jnp.arange(cap.max_faces) < state.num_queue
    heap = _relabelled(state)
    info = heap[layout.faces + state.queue]
    label_p = _label(info)
    op_p = jnp.where(in_queue, ops[label_p], -1)
    new_label = jnp.where(op_p == RELABEL, labels[label_p, 0], label_p)
    return state._replace(
        heap=heap,
        relabel_at=jnp.where(in_queue, layout.faces + state.queue, layout.junk),
        relabel_values=(info & ~0xFF) | new_label,
        overflowed=state.overflowed | jnp.any(op_p > RELABEL),
    )


def _relabelled(state):
    """The heap with the pending relabels written."""
    return state.heap.at[state.relabel_at].set(state.relabel_values, mode="promise_in_bounds")


def _advance(state):
    iteration = state.iteration + 1
    return state._replace(
        iteration=iteration,
        tets_per_iteration=state.tets_per_iteration.at[iteration].set(state.num_tets),
    )


def _develop(state, ops, labels, iterations, cap: Capacity, space: _Space, min_edge):
    """Run the iterations: full ones while the body can take another tet, then light ones.

    The full iteration gives the light one's result on a full body, so a batch runs full
    iterations for all its members while any of them has room. A custom batching rule does
    that: under a plain vmap, a while loop whose predicate differs across the batch selects
    its whole carry at every trip (an O(state) copy).
    """
    full = lambda s, o, l: _advance(_full_iteration(s, o, l, cap, space, min_edge))
    light = lambda s, o, l: _advance(_light_iteration(s, o, l, cap, space))

    def loops(full, light, more, room, state, ops, labels):
        state = jax.lax.while_loop(
            lambda s: more(s) & room(s), lambda s: full(s, ops, labels), state)
        return jax.lax.while_loop(more, lambda s: light(s, ops, labels), state)

    @jax.custom_batching.custom_vmap
    def run(state, ops, labels, iterations):
        return loops(full, light, lambda s: s.iteration < iterations,
                     lambda s: s.num_tets < cap.max_tets, state, ops, labels)

    @run.def_vmap
    def run_batched(axis_size, in_batched, state, ops, labels, iterations):
        state, ops, labels = jax.tree.map(
            lambda x, b: x if b else jnp.broadcast_to(x, (axis_size,) + jnp.shape(x)),
            (state, ops, labels), tuple(in_batched[:3]))
        full_b, light_b = jax.vmap(full), jax.vmap(light)
        if in_batched[3]:  # members stop at their own counts: the others wait, masked
            stop = iterations

            def masked(step):
                def run_step(s, o, l):
                    new = step(s, o, l)
                    keep = s.iteration < stop
                    return jax.tree.map(
                        lambda a, b: jnp.where(keep.reshape((-1,) + (1,) * (a.ndim - 1)), a, b),
                        new, s)
                return run_step

            full_b, light_b = masked(full_b), masked(light_b)
            # A member that has reached its count stops counting, so ask every member.
            more = lambda s: jnp.any(s.iteration < stop)
            room = lambda s: jnp.any((s.num_tets < cap.max_tets) & (s.iteration < stop))
        else:
            # All members iterate in step, so their iteration counters agree.
            more = lambda s: s.iteration[0] < iterations
            room = lambda s: jnp.any(s.num_tets < cap.max_tets)
        out = loops(full_b, light_b, more, room, state, ops, labels)
        return out, jax.tree.map(lambda _: True, out)

    return run(state, ops, labels, iterations)


# -------------------------------------------------------------------- result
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


# -------------------------------------------------------------------- public API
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
