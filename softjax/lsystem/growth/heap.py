"""The heap: one flat `i32` array holding everything an iteration's sequential step writes
(vertex positions as float bits, parent edges, tets, face slots, the spatial hash, scratch
marks), where each region starts in it (`_Layout`), and contiguous reads from it (`_rows`).

One array means one scatter a step, and XLA never has to copy an array to order a read of
it before a write to another.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import jax

from softjax.lsystem.spec import Capacity

if TYPE_CHECKING:
    from softjax.lsystem.growth.spatial_hash import _Space

__all__ = ["_Layout", "_layout", "_rows"]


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


def _rows(heap, starts, width):
    """`heap[starts[..., None] + arange(width)]`, gathered as contiguous slices (much faster
    than element by element): `i32[..., width]`."""
    flat = starts.reshape(-1)
    out = jax.vmap(lambda a: jax.lax.dynamic_slice(heap, (a,), (width,)))(flat)
    return out.reshape(starts.shape + (width,))
