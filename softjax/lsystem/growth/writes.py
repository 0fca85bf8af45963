"""A step's heap writes, stage by stage: each `_*_writes` stage turns the step's decisions
(`softjax.lsystem.growth.decisions`) into the `(at, values)` writes of one kind of heap data,
of a fixed shape declared with `_writes` (`at` junk where nothing is written).

A step concatenates them, in the order of `iteration._WRITE_STAGES`, into one scatter that
is applied at the start of the next step.
"""

from __future__ import annotations

import functools

import jax.numpy as jnp

from softjax.lsystem.genome import RELABEL
from softjax.lsystem.growth.bits import _EXPOSED, _bits, _label, _pack
from softjax.lsystem.growth.decisions import _RUN, _Carry, _Cut, _Divide, _Entries, _Grows
from softjax.lsystem.growth.heap import _Layout
from softjax.lsystem.growth.spatial_hash import _insert, _Space
from softjax.lsystem.growth.tables import _BIG, _CHILDREN
from softjax.lsystem.spec import Capacity
from softjax.mesh.tetmesh import TET_EDGES

__all__ = ["_face_writes", "_item_writes", "_outcome_writes", "_parent_writes",
           "_table_writes", "_tet_writes", "_vertex_writes", "_writes"]


def _writes(*shape):
    """Declare a stage returning heap writes `(at, values)`, both `i32[*shape]` (`at` junk
    where nothing is written): the shape is kept as the stage's `shape` (the shapes of
    `iteration._WRITE_STAGES` give `_NUM_WRITES`), and its result's shapes are checked when
    traced."""

    def declare(stage):
        @functools.wraps(stage)
        def checked(*args):
            at, values = stage(*args)
            assert at.shape == values.shape == shape, (stage.__name__, at.shape, values.shape)
            return at, values

        checked.shape = shape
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
