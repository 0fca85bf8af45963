"""Jittable graph colouring of constraints for the Gauss-Seidel solver.

`TetMesh.build` colours a mesh's edges and tets on the host. A body grown inside `jit`
(`softjax.lsystem.grow`) has no colouring, and without one the solver falls back to averaged
Jacobi, which is much softer. `colour_rows` computes a colouring in pure `jnp` with static
output shapes, so it jits and vmaps over a population of differently grown bodies;
`with_colouring` fills a mesh's `edge_colours` and `tet_colours` with it.

The colouring is greedy in row order (the host colouring's rule) with a cap on the size of
each colour: a row takes the lowest colour that none of its vertices has yet and that holds
fewer than `width` rows. The cap balances the colours, so a table of `num_colours * width`
slots only modestly larger than the number of rows suffices (the solver's cost per pass is
proportional to the table's size, padding included).

Rows are visited one by one in a `lax.fori_loop` of static length (a few microseconds
each); each vertex's used colours are a row of a `bool[num_vertices, num_colours]` table,
which measured as fast as uint32 bitmasks, compiles faster and allows any number of colours.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Int

from softjax.mesh.tetmesh import TetMesh

__all__ = ["EDGE_SLACK", "NUM_COLOURS", "TET_SLACK", "colour_rows", "default_width",
           "uncoloured_rows", "with_colouring"]

# Default table sizes as a multiple of the row capacity: width = ceil(slack * capacity / C).
# Measured at C = 48 on unpadded meshes (capacity = rows), the smallest width that colours
# everything is, as a multiple of rows / C: tets 1.01..1.45 for 4096-tet grown bodies (where
# no vertex is in more than 48 tets), 1.35 box(4, 4, 4), up to 1.68 for the caterpillar and
# 1.52 for the lozenge (voxel meshes have vertices in 32 tets and need ~38 of the 48
# colours, so the cap bites); edges at most 1.30 (lozenge "medlow"). Padding adds slack.
EDGE_SLACK = 1.4
TET_SLACK = 1.8
NUM_COLOURS = 48  # `with_colouring`'s default number of colours


def _check_static(name: str, value, lowest: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < lowest:
        raise ValueError(f"{name} must be a static int >= {lowest}, got {value!r}")
    return int(value)


def colour_rows(
    rows: Int[Array, "num_rows k"],
    row_mask: Bool[Array, " num_rows"],
    num_vertices: int,
    num_colours: int,
    width: int,
) -> tuple[Int[Array, "num_colours width"], Bool[Array, ""]]:
    """Colour constraint rows so that no two rows of one colour share a vertex (jittable).

    Greedy in row order: each valid row takes the lowest colour that none of its vertices
    already has and that holds fewer than `width` rows. Pure `jnp`; jit- and vmappable
    (`num_vertices`, `num_colours`, `width` are static).

    Args:
        rows: `i32[num_rows, k]` vertex indices of each constraint (edges: k = 2, tets: 4),
            in `[0, num_vertices)` for the valid rows (masked rows may hold anything).
        row_mask: `bool[num_rows]`, which rows are real constraints.
        num_vertices: number of vertex slots, > every index of a valid row.
        num_colours: number of colours `C` (table rows), >= 1.
        width: most rows of one colour `W` (table columns), >= 1.

    Returns:
        `(table, overflow)`: `table` is `i32[C, W]`; row `c` lists the row indices of colour
        `c` in increasing order, padded with -1 at its end. `overflow` is True when some valid
        row found no colour (all colours free at its vertices were full): that row is absent
        from the table, so the caller must then not use the table (fall back to Jacobi, or
        colour again with more colours or a larger width). A mesh with a vertex in more than
        `C` rows always overflows. Masked rows never appear.

    Raises:
        ValueError: on bad shapes or static arguments, or (concrete input only) a valid row
            with a vertex index outside `[0, num_vertices)`.
    """
    num_vertices = _check_static("num_vertices", num_vertices, 1)
    num_colours = _check_static("num_colours", num_colours, 1)
    width = _check_static("width", width, 1)
    rows, row_mask = jnp.asarray(rows), jnp.asarray(row_mask)
    if rows.ndim != 2 or not jnp.issubdtype(rows.dtype, jnp.integer):
        raise ValueError(f"rows must be integers of shape (num_rows, k), got {rows.shape} "
                         f"{rows.dtype}")
    if row_mask.shape != rows.shape[:1] or row_mask.dtype != jnp.bool_:
        raise ValueError(f"row_mask must be bool of shape {rows.shape[:1]}, got "
                         f"{row_mask.shape} {row_mask.dtype}")
    if not isinstance(rows, jax.core.Tracer) and not isinstance(row_mask, jax.core.Tracer):
        r = np.asarray(rows)[np.asarray(row_mask)]
        if r.size and (r.min() < 0 or r.max() >= num_vertices):
            raise ValueError(f"valid rows index vertices in [{r.min()}, {r.max()}], expected "
                             f"[0, {num_vertices - 1}]")
    return _colour_rows(rows.astype(jnp.int32), row_mask, num_vertices, num_colours, width)


@functools.partial(jax.jit, static_argnums=(2, 3, 4))
def _colour_rows(rows, row_mask, num_vertices, num_colours, width):
    num_rows, k = rows.shape
    used0 = jnp.zeros((num_vertices, num_colours), bool)  # colours taken at each vertex
    count0 = jnp.zeros(num_colours, jnp.int32)
    table0 = jnp.full((num_colours, width), -1, jnp.int32)
    if num_rows == 0:
        return table0, jnp.zeros((), bool)

    def visit(i, carry):
        used, count, table, overflow = carry
        r, valid = rows[i], row_mask[i]
        taken = count >= width  # full colours are closed to every row
        for j in range(k):  # k is tiny and static
            taken = taken | used[r[j]]
        colour = jnp.argmin(taken)  # the lowest open colour (0 when none is)
        ok = valid & ~taken[colour]
        # A row that is not placed writes nowhere: its table index is out of range (dropped)
        # and it marks no colour as used.
        table = table.at[jnp.where(ok, colour, num_colours), count[colour]].set(i, mode="drop")
        count = count.at[colour].add(ok.astype(jnp.int32))
        used = used.at[r, colour].set(used[r, colour] | ok)
        return used, count, table, overflow | (valid & ~ok)

    carry = (used0, count0, table0, jnp.zeros((), bool))
    _, _, table, overflow = jax.lax.fori_loop(0, num_rows, visit, carry)
    return table, overflow


def default_width(capacity: int, num_colours: int, slack: float) -> int:
    """`ceil(slack * capacity / num_colours)`, at least 1: a table of `slack * capacity` slots."""
    return max(1, math.ceil(slack * capacity / num_colours))


def uncoloured_rows(
    table: Int[Array, "num_colours width"], row_mask: Bool[Array, " num_rows"]
) -> Bool[Array, " num_rows"]:
    """Valid rows that `table` does not list (jittable): empty unless the colouring overflowed.

    A solver could project these few rows by Jacobi after the coloured passes instead of
    giving up on Gauss-Seidel for the whole body.
    """
    num_rows = row_mask.shape[-1]
    listed = jnp.where(table >= 0, table, num_rows).reshape(-1)
    present = jnp.zeros(num_rows, bool).at[listed].set(True, mode="drop")
    return row_mask & ~present


def with_colouring(
    mesh: TetMesh,
    num_colours: int = NUM_COLOURS,
    edge_width: int | None = None,
    tet_width: int | None = None,
    colour_edges: bool = True,
) -> tuple[TetMesh, Bool[Array, ""]]:
    """The mesh with `edge_colours` and `tet_colours` computed by `colour_rows` (jittable).

    For one mesh; `jax.vmap` it over a stacked batch (all meshes then get tables of one
    shape). Existing colourings are replaced.

    Args:
        mesh: a (padded) `TetMesh` without a batch axis.
        num_colours: colours `C` of both tables (static); a vertex in more than `C` edges or
            `C` tets makes the colouring overflow.
        edge_width: columns of the edge table (static); default
            `ceil(EDGE_SLACK * max_edges / C)`.
        tet_width: columns of the tet table (static); default
            `ceil(TET_SLACK * max_tets / C)`.
        colour_edges: colour the edges too (static). A solver that reads only `tet_colours`
            passes False: `edge_colours` is then None and only the tets can overflow (grown
            bodies have vertices in more edges than tets, so edges overflow more often).

    Returns:
        `(mesh, overflow)`: `overflow` (bool scalar) is True when a table misses a valid row;
        such a mesh must not be simulated with the Gauss-Seidel solver (use the Jacobi
        solver, or colour again with a larger `num_colours` or width).

    Raises:
        ValueError: a batched mesh, or bad static arguments.
    """
    if mesh.tets.ndim != 2 or mesh.edges.ndim != 2:
        raise ValueError(f"with_colouring takes one mesh (vmap it for a batch), got tets of "
                         f"shape {mesh.tets.shape}")
    if not isinstance(colour_edges, bool):
        raise ValueError(f"colour_edges must be a static bool, got {colour_edges!r}")
    num_colours = _check_static("num_colours", num_colours, 1)
    if tet_width is None:
        tet_width = default_width(mesh.tets.shape[0], num_colours, TET_SLACK)
    num_v = mesh.vertices.shape[0]
    tet_table, overflow = colour_rows(mesh.tets, mesh.tet_mask, num_v, num_colours, tet_width)
    edge_table = None
    if colour_edges:
        if edge_width is None:
            edge_width = default_width(mesh.edges.shape[0], num_colours, EDGE_SLACK)
        edge_table, edge_overflow = colour_rows(mesh.edges, mesh.edge_mask, num_v, num_colours,
                                                edge_width)
        overflow = overflow | edge_overflow
    elif edge_width is not None:
        raise ValueError(f"edge_width={edge_width!r} was given but colour_edges is False")
    mesh = dataclasses.replace(mesh, edge_colours=edge_table, tet_colours=tet_table)
    return mesh, overflow
