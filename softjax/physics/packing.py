"""Different bodies as one disjoint mesh, so that every gather and scatter of the solver
indexes one array instead of a batch of them: `disjoint_union` lays a stacked batch of
padded meshes side by side, `pack_bodies` packs only their real rows into a budget
(`packed_size` gives the budget that fits), so small bodies do not pay for the largest
one's padding. `softjax.physics.rollout.simulate_bodies` runs them.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from softjax.mesh.tetmesh import TetMesh

__all__ = ["disjoint_union", "pack_bodies", "packed_size"]


def disjoint_union(meshes: TetMesh) -> TetMesh:
    """One mesh holding the `B` meshes of a stacked batch (leading axis `B`, one padded
    shape) side by side: body `b`'s vertex `i` is vertex `b * V + i`; its rows come after
    body `b - 1`'s. Colour tables are merged colour by colour (bodies share no vertex, so
    one colour of every body is still one parallel pass). Jittable."""
    b, v = meshes.vertices.shape[:2]
    offset = lambda rows, size: (rows + (jnp.arange(b) * size).reshape((b,) + (1,) *
                                                                        (rows.ndim - 1)))
    flat = lambda a: a.reshape((-1,) + a.shape[2:])

    def table(t, rows):
        if t is None:
            return None
        t = jnp.where(t >= 0, offset(t, rows), -1)  # [B, C, W]
        return jnp.swapaxes(t, 0, 1).reshape(t.shape[1], -1)

    return TetMesh(
        vertices=flat(meshes.vertices), tets=flat(offset(meshes.tets, v)),
        vertex_mask=flat(meshes.vertex_mask), tet_mask=flat(meshes.tet_mask),
        edges=flat(offset(meshes.edges, v)), edge_mask=flat(meshes.edge_mask),
        faces=flat(offset(meshes.faces, v)), face_mask=flat(meshes.face_mask),
        ties=flat(offset(meshes.ties, v)), tie_mask=flat(meshes.tie_mask),
        edge_colours=table(meshes.edge_colours, meshes.edges.shape[1]),
        tet_colours=table(meshes.tet_colours, meshes.tets.shape[1]))


def pack_bodies(meshes: TetMesh, max_tets: int, max_vertices: int):
    """The real rows of a stacked batch of `B` padded meshes, packed body after body into
    one disjoint mesh of `max_tets` tet and `max_vertices` vertex slots (jittable), so that
    small bodies do not pay for the largest one's padding.

    Bodies are taken in order while they fit: body `b` is packed when it and every body
    before it fit the budget; the rest are left out (`fits` False; `simulate_bodies` fails
    them). Ties, edges and faces keep their `B x R` slots, renumbered (masked for bodies
    left out). The packed mesh has no colouring (the solver colours it in `jit`).

    Returns:
        `(mesh, vertex_body, tet_body, vertex_slot, fits)`: the packed `TetMesh`; the body of
        each packed vertex `i32[max_vertices]` and tet `i32[max_tets]` (`B` for padding);
        where each body's vertex went `i32[B, V]` (`max_vertices` for padding and bodies
        left out); `bool[B]`.
    """
    if isinstance(max_tets, bool) or not isinstance(max_tets, int) or max_tets < 1:
        raise ValueError(f"max_tets must be a static int >= 1, got {max_tets!r}")
    if (isinstance(max_vertices, bool) or not isinstance(max_vertices, int)
            or max_vertices < 4):
        raise ValueError(f"max_vertices must be a static int >= 4, got {max_vertices!r}")
    b, v = meshes.vertices.shape[:2]
    vm, tm = meshes.vertex_mask, meshes.tet_mask
    nv, nt = jnp.sum(vm, 1, dtype=jnp.int32), jnp.sum(tm, 1, dtype=jnp.int32)
    vend, tend = jnp.cumsum(nv), jnp.cumsum(nt)
    fits = (vend <= max_vertices) & (tend <= max_tets)
    vm, tm = vm & fits[:, None], tm & fits[:, None]
    slot = jnp.where(vm, (vend - nv)[:, None] + jnp.cumsum(vm, 1, dtype=jnp.int32) - 1,
                     max_vertices)  # [B, V]
    tslot = jnp.where(tm, (tend - nt)[:, None] + jnp.cumsum(tm, 1, dtype=jnp.int32) - 1,
                      max_tets).reshape(-1)  # [B T]
    body = lambda n: jnp.broadcast_to(jnp.arange(b, dtype=jnp.int32)[:, None], (b, n))

    def renumber(rows):  # [B, R, k] vertex indices -> packed ones
        r = jnp.clip(rows, 0, v - 1).reshape(b, -1)
        return jnp.take_along_axis(slot, r, 1).reshape(rows.shape)

    def keep_slots(rows, mask):
        ok = mask & fits[:, None]
        return (jnp.where(ok[..., None], renumber(rows), 0).reshape(-1, rows.shape[-1]),
                ok.reshape(-1))

    into = lambda size, fill, dest, values: jnp.full((size,) + values.shape[1:], fill,
                                                      values.dtype).at[dest].set(
        values, mode="drop")
    flat_slot = slot.reshape(-1)
    tets = into(max_tets, 0, tslot, renumber(meshes.tets).reshape(-1, 4))
    edges, edge_mask = keep_slots(meshes.edges, meshes.edge_mask)
    faces, face_mask = keep_slots(meshes.faces, meshes.face_mask)
    ties, tie_mask = keep_slots(meshes.ties, meshes.tie_mask)
    mesh = TetMesh(
        vertices=into(max_vertices, 0.0, flat_slot, meshes.vertices.reshape(-1, 3)),
        tets=tets, vertex_mask=into(max_vertices, False, flat_slot, vm.reshape(-1)),
        tet_mask=into(max_tets, False, tslot, tm.reshape(-1)), edges=edges,
        edge_mask=edge_mask, faces=faces, face_mask=face_mask, ties=ties, tie_mask=tie_mask)
    vertex_body = into(max_vertices, b, flat_slot, body(v).reshape(-1))
    tet_body = into(max_tets, b, tslot, body(meshes.tets.shape[1]).reshape(-1))
    return mesh, vertex_body, tet_body, slot, fits


def packed_size(meshes: TetMesh) -> tuple[int, int]:
    """The real tets and vertices of a (concrete) stacked batch: the smallest budget of
    `pack_bodies` / `simulate_bodies(max_tets=, max_vertices=)` that packs every body."""
    return (int(np.asarray(meshes.tet_mask).sum()), int(np.asarray(meshes.vertex_mask).sum()))
