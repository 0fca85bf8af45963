"""Per-body sums over a disjoint mesh, and their way back to the vertices.

A `Model` holds one mesh. With `segments == 1` it is `P` copies of one body (population
innermost). With `segments = B > 1` it is `B` different bodies side by side (`P` = 1), in
one of two layouts:

* equal blocks (`vertex_body` None): body `b` owns vertices `b * V/B .. (b + 1) * V/B - 1`,
  each padded to one size (`packing.disjoint_union`);
* packed (`vertex_body` `i32[V]`, `tet_body` `i32[T]`): only the real rows, body after body,
  with the padding at the end marked `B` (`packing.pack_bodies`), so a batch of small bodies
  does not pay for the largest one's padding.

The sums are over the leading (vertex or tet) axis and return `[B, ...]` (`[1, ...]` for
`segments == 1`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from softjax.physics.types import Model

__all__ = ["tet_any", "to_vertices", "vertex_sum"]


def vertex_sum(model: Model, a):
    """`a` `[V, ...]` summed per body: `[B, ...]`."""
    s = model.segments
    if model.vertex_body is None:
        return jnp.sum(a.reshape((s, -1) + a.shape[1:]), 1)
    return jax.ops.segment_sum(a, model.vertex_body, s + 1)[:s]


def tet_any(model: Model, a):
    """Boolean `a` `[T, ...]` or-ed per body: `[B, ...]`."""
    s = model.segments
    if model.tet_body is None:
        return jnp.any(a.reshape((s, -1) + a.shape[1:]), 1)
    return jax.ops.segment_max(a.astype(jnp.int32), model.tet_body, s + 1)[:s] > 0


def to_vertices(model: Model, a):
    """Per-body `a` `[B, ...]` given to each body's vertices: `[V, ...]` (the packed
    layout's padding vertices get zeros)."""
    if model.vertex_body is None:
        return jnp.repeat(a, model.mass.shape[0] // model.segments, axis=0)
    pad = jnp.zeros((1,) + a.shape[1:], a.dtype)
    return jnp.concatenate([a, pad], 0)[model.vertex_body]
