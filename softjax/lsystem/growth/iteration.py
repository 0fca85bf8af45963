"""One iteration of growth over the queue, and the loop over iterations.

An iteration lists the queue's grow and divide entries (`_tables`), decides and writes them
in queue order in a sequential loop of O(1) steps (`_step`, `_sequential`), then assembles
the next queue with prefix sums (`_requeue`); a body with no room for another tet runs the
light iteration instead. `_develop` runs the iterations, with batching rules that keep a
vmapped population from copying its whole carry at every trip of a loop.

`_WRITE_STAGES` lists the stages of `softjax.lsystem.growth.writes` in the order a step
concatenates their writes; their shapes give `_NUM_WRITES`, the writes of one step.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from softjax.lsystem.genome import GROW, RELABEL
from softjax.lsystem.growth.bits import _label
from softjax.lsystem.growth.decisions import (
    _Carry,
    _divide_geometry,
    _divide_outcome,
    _grow_geometry,
    _grow_outcomes,
    _more,
    _new_vertex_ids,
    _read_entries,
    _Tables,
)
from softjax.lsystem.growth.heap import _Layout, _layout
from softjax.lsystem.growth.spatial_hash import _lookup, _Space
from softjax.lsystem.growth.state import _relabelled, _State
from softjax.lsystem.growth.tables import _BIG
from softjax.lsystem.growth.writes import (
    _face_writes,
    _item_writes,
    _outcome_writes,
    _parent_writes,
    _table_writes,
    _tet_writes,
    _vertex_writes,
)
from softjax.lsystem.spec import Capacity

__all__ = ["_NUM_WRITES", "_WRITE_STAGES", "_advance", "_develop", "_full_iteration",
           "_light_iteration"]


# The write stages, in the order a step concatenates their writes (see `_step`).
_WRITE_STAGES = (_vertex_writes, _parent_writes, _table_writes, _tet_writes, _face_writes,
                 _item_writes, _outcome_writes)
_NUM_WRITES = sum(math.prod(stage.shape) for stage in _WRITE_STAGES)  # per step


def _exclusive_cumsum(x):
    return jnp.cumsum(x, axis=-1) - x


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
