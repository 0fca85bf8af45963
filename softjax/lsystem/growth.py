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

Afterwards the next queue is assembled with prefix sums: each entry contributes its face
(relabelled, skipped or blocked) if the face survived the iteration, or its new faces.
"""

from __future__ import annotations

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


class _Layout:
    """Where each array lives in the heap, one flat `i32` array holding everything the
    sequential step writes (vertex positions as float bits). One array means one scatter a
    step, and XLA never has to copy an array to order a read of it before a write to
    another. The last element is junk: a write that must not happen goes there."""

    def __init__(self, cap: Capacity, space: _Space):
        offset = 0
        for name, size in (("vertices", 3 * cap.max_vertices),
                           ("parents", 2 * cap.max_vertices), ("tets", 4 * cap.max_tets),
                           ("faces", 4 * cap.max_tets), ("table", 8 * space.size),
                           ("divided", cap.max_tets), ("outcome", cap.max_faces),
                           ("items", 2 * cap.max_faces)):
            setattr(self, name, offset)
            offset += size
        self.junk = offset
        self.size = offset + 1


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
    layout = _Layout(cap, space)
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


_NUM_WRITES = 18 + 12 + 48 + 32 + 33 + 36 + 6 + 1  # vertices, parents, hash, tets, ...


def _apply(c):
    """Write the heap changes decided by the previous step.

    The step is software-pipelined: it first writes what the previous step decided, then
    reads the updated heap to decide the next entry's writes. Written the natural way (read,
    decide, write), XLA cannot always order the reads before the in-place write and copies
    the whole heap every step.
    """
    at, values = c["pending"]
    return dict(c, heap=c["heap"].at[at].set(values, mode="promise_in_bounds"))


def _no_writes(layout):
    i32 = jnp.int32
    return jnp.full(_NUM_WRITES, layout.junk, i32), jnp.zeros(_NUM_WRITES, i32)


def _step(c, cap: Capacity, space: _Space, layout: _Layout, min_edge):
    """Write the previous step's changes, then decide the next divide entry's, or the next
    run of up to `_RUN` grow entries' (a no-op once the iteration's loop is done)."""
    i32 = jnp.int32
    num_faces, num_tets, num_verts = cap.max_faces, cap.max_tets, cap.max_vertices
    junk = layout.junk
    c = _apply(c)
    heap, k_ = c["heap"], c["const"]
    active = _more(c, cap)
    lanes = jnp.arange(_RUN, dtype=i32)
    local4 = jnp.arange(4, dtype=i32)
    p6 = k_["struct_pos"][jnp.minimum(c["i"] + lanes, num_faces - 1)]
    entry = k_["entry"][p6]  # [6, 3]: slot, label, op
    s6, label6 = entry[:, 0], entry[:, 1]
    t6, k6 = s6 // 4, s6 % 4
    # The run: the grow entries before the first divide among the next six (0: a divide).
    is_grow_lane = (entry[:, 2] == GROW) & (c["i"] + lanes < k_["num_struct"])
    run = jnp.sum(jnp.cumprod(is_grow_lane.astype(i32)), dtype=i32)
    is_div = run == 0
    rows6 = _rows(heap, layout.tets + 4 * t6, 4)
    info6 = _rows(heap, layout.faces + 4 * t6, 4)
    stamp6 = heap[layout.divided + t6]
    # Marks are stamped with the iteration, so the scratch regions need no reset.
    this = k_["stamp"]
    divided6 = jnp.where(stamp6 // (num_faces + 1) == this, stamp6 % (num_faces + 1), _BIG)
    corners6 = _floats(_rows(heap, layout.vertices + 3 * rows6, 3))  # [6, 4, 3]
    rules6 = k_["labels"][label6]  # [6, 4]
    nt, nv, ne = c["num_tets"], c["num_vertices"], c["num_exposed"]

    # A run of grows: the apexes over the faces (a, b, c), outward.
    rot6 = _rot(jnp.take_along_axis(info6, k6[:, None], 1)[:, 0])
    local = jnp.take_along_axis(jnp.asarray(TET_FACES)[k6], (rot6[:, None] + jnp.arange(3)) % 3,
                                axis=1)  # [6, 3]
    face6 = jnp.take_along_axis(rows6, local, 1)
    pa, pb, pc = (jnp.take_along_axis(corners6, local[:, j, None, None], 1)[:, 0] for j in range(3))
    normal = jnp.cross(pb - pa, pc - pa)
    mean_edge = (_norm(pb - pa) + _norm(pc - pb) + _norm(pa - pc)) / 3
    apex6 = (pa + pb + pc) / 3 + normal * (np.sqrt(2.0 / 3.0) * mean_edge / _norm(normal))[:, None]

    # A divide of the first entry's tet: midpoints, cut diagonal, children's shortest edge.
    p, t, k = p6[0], t6[0], k6[0]
    parent, corners, info4 = rows6[0], corners6[0], info6[0]
    end_a, end_b = corners[jnp.asarray(TET_EDGES[:, 0])], corners[jnp.asarray(TET_EDGES[:, 1])]
    mids = (end_a + end_b) / 2  # [6, 3]
    ends = corners[jnp.asarray(_DIAGONAL_ENDS)]  # [3, 2, 2, 3]
    diag_len = _norm(ends[:, 0].sum(1) - ends[:, 1].sum(1)) / 2
    d = jnp.argmax(diag_len <= jnp.min(diag_len) * (1 + DIAGONAL_TIE))
    shortest = jnp.minimum(jnp.min(_norm(end_a - end_b)) / 2, jnp.min(diag_len))

    points = jnp.where(is_div, mids, apex6)
    found, window = _lookup(heap, layout, points, space)

    # Grow outcomes in queue order: capacity first (skipped), then a vertex where the apex
    # would go (blocked) -- an existing one, or an earlier apex of this run.
    valid_g = active & (lanes < run) & (divided6 > p6)
    gap = apex6[:, None, :] - apex6[None, :, :]
    close = jnp.sum(gap * gap, -1) <= space.tolerance**2
    grown, blocked_g, count = [], [], i32(0)
    for j in range(_RUN):  # unrolled, scalar logic
        fits = (nt + count < num_tets) & (nv + count < num_verts) & (
            ne + 2 * count + 2 <= num_faces)
        taken = found[j] >= 0
        for m in range(j):
            taken = taken | (grown[m] & close[j, m])
        grown.append(valid_g[j] & fits & ~taken)
        blocked_g.append(valid_g[j] & fits & taken)
        count = count + grown[j]
    grown, blocked_g = jnp.stack(grown), jnp.stack(blocked_g)
    rank = jnp.cumsum(grown) - grown
    num_grown = jnp.sum(grown, dtype=i32)

    # Divide outcome.
    valid_d = active & is_div & (divided6[0] > p)
    is_new = found < 0
    num_new = jnp.sum(is_new, dtype=i32)
    exposed4 = _exposed(info4)
    num_exp = jnp.sum(exposed4, dtype=i32)
    fits_d = (nt + 7 <= num_tets) & (nv + num_new <= num_verts) & (ne + 3 * num_exp <= num_faces)
    # A midpoint may reuse only the recorded midpoint of the same edge (a neighbour's hanging
    # node); landing on any other vertex (another edge's midpoint, an apex: parts of the body
    # that grew into each other) blocks the divide, as an apex on a vertex blocks a grow.
    ends = jnp.sort(parent[jnp.asarray(TET_EDGES)], axis=1)  # [6, 2]
    recorded = _rows(heap, layout.parents + 2 * jnp.maximum(found, 0), 2)  # [6, 2]
    foreign = jnp.any((found >= 0) & jnp.any(recorded != ends, axis=1))
    apply_d = valid_d & fits_d & (shortest >= min_edge) & ~foreign
    blocked_d = valid_d & fits_d & ((shortest < min_edge) | foreign)

    # New vertices (apexes, or the midpoints not found, in edge order) and their hash rows.
    mid_ids = jnp.where(is_new, nv + jnp.cumsum(is_new) - 1, found)
    new_ids = jnp.where(is_div, jnp.where(apply_d & is_new, mid_ids, -1),
                        jnp.where(grown, nv + rank, -1))
    vertex_at = jnp.where(new_ids[:, None] >= 0,
                          layout.vertices + 3 * new_ids[:, None] + jnp.arange(3), junk)
    table_at, table_values = _insert(heap, layout, points, jnp.maximum(new_ids, 0), new_ids >= 0,
                                     window, space)
    # A divide records each midpoint's parent edge (new or reused), for the ties.
    parents_at = jnp.where(apply_d, layout.parents + 2 * mid_ids[:, None] + jnp.arange(2), junk)

    # Tets: a divide's first child takes the parent's row, the others are appended; grown
    # tets (a, b, c, apex) are appended.
    children = jnp.concatenate([parent, mid_ids])[jnp.asarray(_CHILDREN)[d]]  # [8, 4]
    div_rows = jnp.concatenate([t[None], nt + jnp.arange(7, dtype=i32)])
    grow_rows = jnp.concatenate([jnp.where(grown, nt + rank, -1), jnp.full(2, -1, i32)])
    tet_rows = jnp.where(is_div, jnp.where(apply_d, div_rows, -1), grow_rows)
    grow_tets = jnp.concatenate([jnp.concatenate([face6, (nv + rank)[:, None]], 1),
                                 jnp.zeros((2, 4), i32)])
    tet_at = jnp.where(tet_rows[:, None] >= 0, layout.tets + 4 * tet_rows[:, None] + local4, junk)
    tet_values = jnp.where(is_div, children, grow_tets)

    # Face slots. A divide: each exposed parent face's 4 sub-faces are exposed, with the
    # rule's labels on the divided face and the current label on the others (relabelled if
    # their entry came earlier); every other slot is interior.
    qpos4 = k_["qpos"][4 * t + local4]
    rot4, label4 = _rot(info4), _label(info4)
    relabelled = (qpos4 < p) & (k_["ops"][label4] == RELABEL)
    current4 = jnp.where(relabelled, k_["labels"][label4, 0], label4)
    sub_labels = jnp.where((local4 == k)[:, None], rules6[0][None, :], current4[:, None])
    lookup = (d, local4[:, None], rot4[:, None], local4[None, :])
    sc, ss = jnp.asarray(_SUB_CHILD)[lookup], jnp.asarray(_SUB_SLOT)[lookup]  # [4, 4]
    sr = jnp.asarray(_SUB_ROT)[lookup]
    at32 = jnp.where(exposed4[:, None], sc * 4 + ss, 32)
    div_info = jnp.zeros(33, i32).at[at32].set(_pack(sub_labels, sr, True))
    div_slots = jnp.concatenate([(div_rows[:, None] * 4 + local4).reshape(32), jnp.zeros(1, i32)])
    div_ok = jnp.concatenate([jnp.full(32, True), jnp.zeros(1, bool)]) & apply_d
    # A grown tet's slots: (b, c, apex) Y, (c, a, apex) Z [local (a, apex, c), rotated by
    # 2], (a, b, apex) X, the base, interior; and the face it grew on becomes interior.
    base_info = jnp.take_along_axis(info6, k6[:, None], 1)[:, 0] & ~_EXPOSED
    grow_info = jnp.stack([_pack(rules6[:, 1], 0, True), _pack(rules6[:, 2], 2, True),
                           _pack(rules6[:, 0], 0, True), jnp.zeros(_RUN, i32), base_info], 1)
    grow_slots = jnp.concatenate([4 * (nt + rank)[:, None] + local4, s6[:, None]], 1)
    pad3 = jnp.zeros(3, i32)
    face_ok = jnp.where(is_div, div_ok, jnp.concatenate(
        [jnp.broadcast_to(grown[:, None], (_RUN, 5)).reshape(-1), pad3 > 0]))
    face_at = jnp.where(face_ok, layout.faces + jnp.where(
        is_div, div_slots, jnp.concatenate([grow_slots.reshape(-1), pad3])), junk)
    face_values = jnp.where(is_div, div_info, jnp.concatenate([grow_info.reshape(-1), pad3]))

    # Enqueued: the divided face's sub-faces, then the other exposed faces' in queue order
    # (those still waiting this iteration first, then those already re-enqueued); each grow
    # its faces X, Y, Z.
    key = jnp.where(qpos4 < p, qpos4 + num_faces, qpos4)
    key = jnp.where(exposed4, key, _BIG).at[k].set(-1)
    order = jnp.sum((key[None, :] < key[:, None])
                    | ((key[None, :] == key[:, None]) & (local4[None, :] < local4[:, None])), 1)
    div_items = jnp.zeros(18, i32).at[(order[:, None] * 4 + local4).reshape(16)].set(
        (4 * div_rows[sc] + ss).reshape(16))
    div_count = jnp.where(apply_d, 4 * num_exp, 0)
    grow_items = (4 * (nt + rank)[:, None] + jnp.array([2, 0, 1], i32)).reshape(-1)
    grow_pos = (3 * rank[:, None] + jnp.arange(3)).reshape(-1)
    grow_ok = jnp.broadcast_to(grown[:, None], (_RUN, 3)).reshape(-1)
    item_pos = c["num_items"] + jnp.where(is_div, jnp.arange(18), grow_pos)
    item_ok = jnp.where(is_div, jnp.arange(18) < div_count, grow_ok)
    item_entry = jnp.where(is_div, p, jnp.repeat(p6, 3))
    item_at = jnp.where(item_ok[:, None], layout.items + 2 * item_pos[:, None] + jnp.arange(2),
                        junk)
    item_values = jnp.stack([jnp.where(is_div, div_items, grow_items), item_entry], 1)

    # Outcomes (1 applied, 2 blocked) and the divide's mark on its tet.
    decided = jnp.where(is_div, (lanes == 0) & (apply_d | blocked_d), grown | blocked_g)
    outcome = jnp.where(is_div, jnp.where(apply_d, 1, 2), jnp.where(grown, 1, 2))
    outcome_at = jnp.where(decided, layout.outcome + p6, junk)
    outcome = this * 4 + outcome
    divided_at = jnp.where(apply_d, layout.divided + t, junk)

    at = jnp.concatenate([vertex_at.reshape(-1), parents_at.reshape(-1), table_at.reshape(-1),
                          tet_at.reshape(-1), face_at, item_at.reshape(-1), outcome_at,
                          divided_at[None]])
    values = jnp.concatenate([_bits(points).reshape(-1), ends.reshape(-1),
                              table_values.reshape(-1),
                              tet_values.reshape(-1), face_values, item_values.reshape(-1),
                              outcome, (this * (num_faces + 1) + p)[None]])

    added_tets = jnp.where(is_div, 7 * apply_d, num_grown)
    i_next = c["i"] + jnp.where(is_div, 1, run)
    # Fewer than 7 free tets: no divide can apply, go straight to the next grow.
    i_next = jnp.where(num_tets - nt - added_tets < 7, k_["next_grow"][i_next], i_next)
    return dict(
        c,
        pending=(at, values),
        i=jnp.where(active, i_next, c["i"]),
        num_tets=nt + added_tets,
        num_vertices=nv + jnp.where(is_div, num_new * apply_d, num_grown),
        num_exposed=ne + jnp.where(is_div, 3 * num_exp * apply_d, 2 * num_grown),
        num_items=c["num_items"] + jnp.where(is_div, div_count, 3 * num_grown),
    )


def _more(c, cap: Capacity):
    return (c["i"] < c["const"]["num_struct"]) & (c["num_tets"] < cap.max_tets)


def _full_iteration(state, ops, labels, cap: Capacity, space: _Space, min_edge):
    """Process the queue as it stood at the start of the iteration, front to back."""
    layout = _Layout(cap, space)
    num_faces, num_tets = cap.max_faces, cap.max_tets
    num_slots = 4 * num_tets
    i32 = jnp.int32
    pos = jnp.arange(num_faces, dtype=i32)
    in_queue = pos < state.num_queue
    heap = _relabelled(state)
    slot_p = state.queue
    label_p = _label(heap[layout.faces + slot_p])
    op_p = jnp.where(in_queue, ops[label_p], -1)
    row_p = slot_p // 4
    stamp = state.iteration + 1

    # Grow and divide entries in queue order, for the sequential loop; for each place in
    # that list the next grow's.
    is_struct = in_queue & (op_p > RELABEL)
    num_struct = jnp.sum(is_struct, dtype=i32)
    struct_pos = jnp.full(num_faces, num_faces - 1, i32).at[
        jnp.where(is_struct, jnp.cumsum(is_struct) - 1, num_faces)].set(pos, mode="drop")
    listed_grow = (pos < num_struct) & (op_p[struct_pos] == GROW)
    next_grow = jax.lax.cummin(jnp.where(listed_grow, pos, num_struct), reverse=True)
    next_grow = jnp.concatenate([next_grow, num_struct[None]])
    qpos = state.qpos.at[jnp.where(in_queue, slot_p, num_slots)].set(pos, mode="drop")

    carry = dict(
        # The iteration's constants travel in the carry: a custom_vmap may not close over
        # batched values.
        const=dict(struct_pos=struct_pos, entry=jnp.stack([slot_p, label_p, op_p], 1),
                   num_struct=num_struct, next_grow=next_grow, qpos=qpos, ops=ops,
                   labels=labels, stamp=stamp),
        i=jnp.where(num_tets - state.num_tets < 7, next_grow[0], 0),
        heap=heap, num_tets=state.num_tets, num_vertices=state.num_vertices,
        num_exposed=state.num_exposed, num_items=i32(0), pending=_no_writes(layout),
    )
    c = _masked_while(lambda c: _more(c, cap),
                      lambda c: _step(c, cap, space, layout, min_edge), carry)
    heap = _apply(c)["heap"]

    # Every entry whose face survived the iteration and was not consumed passes through:
    # relabelled, or unchanged (skipped or blocked); a consumed entry gives its new faces.
    marks = heap[layout.divided + row_p]
    divided_at = jnp.where(marks // (num_faces + 1) == stamp, marks % (num_faces + 1), _BIG)
    valid = in_queue & (divided_at >= pos)
    outcome = heap[layout.outcome:layout.outcome + num_faces]
    outcome = jnp.where(outcome // 4 == stamp, outcome % 4, 0)
    applied = outcome == 1
    passes = in_queue & (divided_at == _BIG) & ~applied
    skipped = valid & is_struct & ~applied & (outcome != 2)
    # (The relabels are written at the start of the next iteration, or by `_finalize`:
    # written now, XLA would copy the heap to read the items below first.)
    info_p = heap[layout.faces + slot_p]
    new_label = jnp.where(op_p == RELABEL, labels[label_p, 0], label_p)
    relabel_at = jnp.where(passes, layout.faces + slot_p, layout.junk)
    relabel_values = (info_p & ~0xFF) | new_label

    items = heap[layout.items:layout.items + 2 * num_faces].reshape(num_faces, 2)
    item_slot, item_entry = items[:, 0], items[:, 1]
    is_item = pos < c["num_items"]
    per_entry = jnp.zeros(num_faces, i32).at[jnp.where(is_item, item_entry, num_faces)].add(
        1, mode="drop")
    before = _exclusive_cumsum(jnp.stack([passes.astype(i32), per_entry]))
    passes_before, items_before = before[0], before[1]
    queue = jnp.zeros(num_faces, i32)
    queue = queue.at[jnp.where(passes, passes_before + items_before, num_faces)].set(
        slot_p, mode="drop")
    queue = queue.at[jnp.where(is_item, pos + passes_before[item_entry], num_faces)].set(
        item_slot, mode="drop")
    return state._replace(
        heap=heap, num_vertices=c["num_vertices"], num_tets=c["num_tets"],
        num_exposed=c["num_exposed"], qpos=qpos, queue=queue, relabel_at=relabel_at,
        relabel_values=relabel_values,
        num_queue=jnp.sum(passes, dtype=i32) + c["num_items"],
        overflowed=state.overflowed | jnp.any(skipped),
    )


def _light_iteration(state, ops, labels, cap: Capacity, space: _Space):
    """The iteration of a body with no room for another tet: relabel entries relabel, the
    others are skipped in place, and the queue keeps its order."""
    layout = _Layout(cap, space)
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
    layout = _Layout(cap, space)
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
TRACES = {"grow": 0, "trajectory": 0}
"""How often each compiled function was traced (tests use it to prove nothing recompiles)."""


def _rules(genome):
    genome = genome.astype(jnp.int32)
    return genome[:, 0], genome[:, 1:]


def _grow_impl(genome, iterations, capacity: Capacity, seed_edge: float):
    TRACES["grow"] += 1
    space = _Space(capacity, seed_edge)
    ops, labels = _rules(genome)
    min_edge = np.float32(MIN_EDGE * seed_edge)
    iterations = jnp.clip(iterations, 0, capacity.max_iterations)
    state = _initial_state(genome, capacity, space, seed_edge)
    state = _develop(state, ops, labels, iterations, capacity, space, min_edge)
    return _finalize(state, capacity, space)


def _trajectory_impl(genome, iterations: int, capacity: Capacity, seed_edge: float):
    TRACES["trajectory"] += 1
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
