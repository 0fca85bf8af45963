"""The `Model` and `SimState` of bodies sharing one mesh, and what is read off them.

`init` builds, once per rollout, the static tables the solver reads (masses, rest shapes,
Jacobi counts, muscle fibres or patches) and the initial state of `P` bodies (population
innermost), after resolving the solver a body runs (`resolve_solver`: an uncoloured mesh is
coloured in `jit` and runs "hybrid"). `centroid` and `volume` are what a rollout and its
callers measure.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from softjax.mesh.colouring import uncoloured_rows, with_colouring
from softjax.mesh.tetmesh import TetMesh
from softjax.physics import bodies
from softjax.physics.actuation import muscle_fibres, muscle_patches
from softjax.physics.constraints import rest_edges, rest_inverse, rest_metric
from softjax.physics.types import (
    MATERIAL_BOUNDS,
    Material,
    Model,
    Muscles,
    SimConfig,
    SimState,
    StiffnessCycle,
)
from softjax.physics.validate import check_mesh

__all__ = ["centroid", "colour", "init", "resolve_solver", "resolved_config", "rows_at_vertex",
           "volume"]


def rows_at_vertex(rows, weight, num_vertices: int):
    """How many of the (weighted, 0/1) constraint `rows` touch each vertex, at least 1: the
    Jacobi averaging counts. `rows` `i32[R, k]`, `weight` `f[R]` -> `f[num_vertices]`."""
    per_row = jnp.broadcast_to(weight[:, None], rows.shape)
    return jnp.maximum(jnp.zeros(num_vertices, weight.dtype).at[rows].add(per_row), 1.0)


def resolved_config(config: SimConfig, coloured: bool) -> SimConfig:
    """The solver a body runs: "auto" becomes "gauss_seidel" for a mesh with a tet colouring
    and "hybrid" for one without (it is coloured in `jit`, which can miss rows).

    Raises:
        ValueError: "gauss_seidel" for a mesh without a colouring.
    """
    if config.solver == "auto":
        return dataclasses.replace(config, solver="gauss_seidel" if coloured else "hybrid")
    if config.solver == "gauss_seidel" and not coloured:
        raise ValueError("SimConfig.solver='gauss_seidel' needs a mesh with tet_colours "
                         "(TetMesh.build or mesh.colouring.with_colouring derive them); "
                         "use 'auto' or 'hybrid', which colour it")
    return config


def colour(mesh: TetMesh) -> TetMesh:
    """`mesh` with the tet colouring the solver makes for an uncoloured body (jittable)."""
    return with_colouring(mesh, colour_edges=False)[0]


def resolve_solver(mesh: TetMesh, config: SimConfig) -> tuple[TetMesh, SimConfig]:
    """The mesh and config a body is simulated with (`resolved_config`), the mesh coloured
    here if it has no colouring."""
    coloured = mesh.tet_colours is not None
    return (mesh if coloured else colour(mesh)), resolved_config(config, coloured)


def init(
    mesh: TetMesh,
    material: Material,
    muscles: Muscles | None = None,
    stiffness_cycle: StiffnessCycle | None = None,
    config: SimConfig = SimConfig(),
    initial_velocity=None,
    num_bodies: int = 1,
    segments: int = 1,
    vertex_body=None,
    tet_body=None,
) -> tuple[Model, SimState]:
    """Build the model and the initial state of `num_bodies` bodies sharing `mesh`.

    The static tables (masses, rest shapes, Jacobi counts) are built here, once.

    Args:
        mesh: one (possibly padded) TetMesh, already placed where it should start, at rest.
        material: `Material` with scalar leaves or leaves `f[num_bodies]`.
        muscles: optional `Muscles`; leaves `[M]`/pairs `[M, 2]` (shared) or with a leading
            `num_bodies` axis.
        stiffness_cycle: optional `StiffnessCycle`.
        config: `SimConfig`.
        initial_velocity: optional, m/s: `f[3]`, `f[V, 3]` (shared), or `f[P, 3]`,
            `f[P, V, 3]` with `P = num_bodies` (by number of dimensions: 1, 2 shared, 3).
        num_bodies: population size `P` (static).
        segments: > 1 when `mesh` is that many disjoint bodies of equal size laid end to end
            (`disjoint_union`, with `num_bodies` 1): centroids and failure flags are then
            per body (static).
        vertex_body, tet_body: with `segments`, the body of each vertex `i32[V]` and tet
            `i32[T]` of a packed mesh (`pack_bodies`; `segments` marks padding); None for
            equal blocks.
    """
    check_mesh(mesh)
    mesh, config = resolve_solver(mesh, config)
    x = mesh.vertices
    dtype = x.dtype
    vmask = mesh.vertex_mask.astype(dtype)
    tmask = mesh.tet_mask.astype(dtype)
    num_v = x.shape[0]
    p = num_bodies

    pos = x[mesh.tets]
    vol = jnp.linalg.det(pos[:, 1:] - pos[:, :1]) / 6.0 * tmask
    mass = jnp.zeros(num_v, dtype).at[mesh.tets].add(
        jnp.broadcast_to((config.density * vol / 4.0)[:, None], mesh.tets.shape))
    inv_mass = jnp.where(mass > 0, 1.0 / jnp.where(mass > 0, mass, 1.0), 0.0) * vmask

    material = Material(*(jnp.broadcast_to(jnp.asarray(getattr(material, n), dtype), (p,))
                          for n in MATERIAL_BOUNDS))
    if muscles is not None:
        if muscles.pairs.ndim == 2:
            muscles = jax.tree.map(lambda a: jnp.broadcast_to(a, (p,) + a.shape), muscles)
        elif muscles.pairs.shape[0] != p:
            raise ValueError(f"muscles have a leading axis of {muscles.pairs.shape[0]} bodies, "
                             f"expected {p}")
        # bodies innermost, like the positions
        muscles = Muscles(
            pairs=jnp.moveaxis(muscles.pairs, 0, -1),
            period=jnp.asarray(muscles.period, dtype).T, phase=jnp.asarray(muscles.phase, dtype).T,
            duty=jnp.asarray(muscles.duty, dtype).T, active=muscles.active.T)

    patch = direction = weight = dinv = None
    if muscles is not None and config.muscle_model == "force" and config.muscle_radius > 0:
        patch = muscle_patches(x, mass, mesh.vertex_mask, muscles.pairs, config.muscle_radius)
    if muscles is not None and config.muscle_model == "contract":
        direction, weight = muscle_fibres(x, mesh.tets, mesh.tet_mask, muscles.pairs,
                                          config.contraction_radius)
        dinv = rest_inverse(x, mesh.tets).astype(dtype)
    jacobi_rows = uncoloured_rows(mesh.tet_colours, mesh.tet_mask)
    jacobi_count = rows_at_vertex(mesh.tets, jacobi_rows.astype(dtype), num_v)
    metric, det_inverse = rest_metric(x, mesh.tets)
    model = Model(mesh=mesh, inv_mass=inv_mass, mass=mass, rest_volume=vol,
                  rest_edges=rest_edges(x, mesh.tets).astype(dtype),
                  rest_metric=metric.astype(dtype), rest_det_inverse=det_inverse.astype(dtype),
                  tie_count=rows_at_vertex(mesh.ties, mesh.tie_mask.astype(dtype), num_v),
                  jacobi_rows=jacobi_rows, jacobi_count=jacobi_count,
                  any_jacobi=jnp.any(jacobi_rows),
                  material=material, muscles=muscles, cycle=stiffness_cycle, config=config,
                  patch=patch, fibre_direction=direction, fibre_weight=weight,
                  rest_inverse=dinv, vertex_body=vertex_body, tet_body=tet_body,
                  segments=segments)
    positions = jnp.broadcast_to(x[:, :, None], (num_v, 3, p))
    v = jnp.zeros((num_v, 3, p), dtype)
    if initial_velocity is not None:
        iv = jnp.asarray(initial_velocity, dtype)
        if iv.ndim == 1:
            iv = iv[None, :, None]
        elif iv.ndim == 2 and iv.shape == (num_v, 3):
            iv = iv[:, :, None]
        elif iv.ndim == 2 and iv.shape == (p, 3):
            iv = iv.T[None]
        elif iv.ndim == 3 and iv.shape == (p, num_v, 3):
            iv = jnp.moveaxis(iv, 0, -1)
        else:
            raise ValueError(f"initial_velocity has shape {iv.shape}; expected (3,), "
                             f"({num_v}, 3), ({p}, 3) or ({p}, {num_v}, 3)")
        v = v + iv
    v = v * vmask[:, None, None]
    state = SimState(positions=positions, velocities=v, step=jnp.zeros((), jnp.int32),
                     failed=jnp.zeros((segments if segments > 1 else p,), bool))
    return model, state


def centroid(model: Model, positions):
    """Mass-weighted centroid of the real vertices, `[P, 3]` (m); of each body of a disjoint
    mesh, `[segments, 3]`, when `model.segments > 1`."""
    m = model.mass
    if model.vertex_body is not None:  # packed bodies
        total = bodies.vertex_sum(model, m[:, None] * positions[..., 0])
        return total / jnp.maximum(bodies.vertex_sum(model, m), 1e-12)[:, None]
    if model.segments > 1:
        s = model.segments
        m = m.reshape(s, -1)
        x = positions[..., 0].reshape(s, -1, 3)
        return jnp.einsum("sv,svc->sc", m, x) / jnp.maximum(jnp.sum(m, 1), 1e-12)[:, None]
    return (jnp.einsum("v,vcp->pc", m, positions) / jnp.maximum(jnp.sum(m), 1e-12))


def volume(mesh: TetMesh, positions=None):
    """Total signed volume of the real tets, m³ (jittable)."""
    x = mesh.vertices if positions is None else positions
    p = x[mesh.tets]
    v = jnp.linalg.det(p[:, 1:] - p[:, :1]) / 6.0
    return jnp.sum(jnp.where(mesh.tet_mask, v, 0.0))
