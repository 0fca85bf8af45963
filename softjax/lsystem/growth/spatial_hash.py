"""The spatial hash that finds a vertex near a point in O(1) instead of O(vertices).

A grow looks up where its apex would go and a divide where its midpoints would go. Cells
are 4 x the merge tolerance, so a point's 2x2x2 block of cells covers its tolerance ball;
the table lives in the heap's `table` region (see `softjax.lsystem.growth.heap`), with
linear probing, and nothing is ever removed from it.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from softjax.lsystem.growth.heap import _rows
from softjax.lsystem.growth.tables import _BIG
from softjax.lsystem.spec import MERGE_TOLERANCE, Capacity

__all__ = ["_Space", "_insert", "_lookup"]


# The 2x2x2 block of spatial-hash cells around a point.
_BLOCK = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], np.int32)
_HASH_PRIMES = np.array([73856093, 19349663, 83492791], np.int32)
_WINDOW = 4  # hash rows read per probe step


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


def _hash(cells, size):
    h = cells * jnp.asarray(_HASH_PRIMES)
    return (h[..., 0] ^ h[..., 1] ^ h[..., 2]) & (size - 1)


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
