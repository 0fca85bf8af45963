"""Checks of what a user passes in, each error naming the bad value and what was expected."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from softjax.mesh.tetmesh import TetMesh
from softjax.physics.types import Muscles

__all__ = ["check_mesh", "check_muscles", "check_steps"]


def check_mesh(mesh: TetMesh):
    if not isinstance(mesh, TetMesh):
        raise ValueError(f"mesh must be a softjax.mesh.TetMesh, got {type(mesh).__name__}")
    checks = (("vertices", 2, 3), ("tets", 2, 4), ("edges", 2, 2), ("faces", 2, 3), ("ties", 2, 3))
    for name, ndim, last in checks:
        a = getattr(mesh, name)
        if a.ndim != ndim or a.shape[-1] != last:
            raise ValueError(f"mesh.{name} must have shape (n, {last}) for one robot "
                             f"(vmap for a batch), got {a.shape}")
    if not jnp.issubdtype(mesh.vertices.dtype, jnp.floating):
        raise ValueError(f"mesh.vertices must be floating point, got {mesh.vertices.dtype}")


def check_muscles(muscles: Muscles, mesh: TetMesh, batched: bool):
    if not isinstance(muscles, Muscles):
        raise ValueError(f"muscles must be physics.Muscles, got {type(muscles).__name__}")
    pairs = muscles.pairs
    want = 3 if batched else 2
    if pairs.ndim != want or pairs.shape[-1] != 2:
        shape = "(P, num_muscles, 2)" if batched else "(num_muscles, 2)"
        raise ValueError(f"muscles.pairs must have shape {shape}, got {pairs.shape}")
    if isinstance(pairs, jax.core.Tracer):
        return
    pairs = np.asarray(pairs)
    if not np.issubdtype(pairs.dtype, np.integer):
        raise ValueError(f"muscles.pairs must be integers, got {pairs.dtype}")
    num_v = mesh.vertices.shape[0]
    if pairs.size and (pairs.min() < 0 or pairs.max() >= num_v):
        raise ValueError(f"muscles.pairs index vertices {pairs.min()}..{pairs.max()}, "
                         f"but the mesh has {num_v} vertices")
    if not isinstance(mesh.vertex_mask, jax.core.Tracer) and not isinstance(
            muscles.active, jax.core.Tracer):
        real = np.asarray(mesh.vertex_mask)[pairs]  # [..., M, 2]
        active = np.broadcast_to(np.asarray(muscles.active)[..., None], real.shape)
        if np.any(~real & active):
            raise ValueError("muscles.pairs name padded (masked) vertices of the mesh")


def check_steps(num_steps, record_every):
    if not isinstance(num_steps, int | np.integer) or num_steps < 0:
        raise ValueError(f"num_steps must be a non-negative int (static), got {num_steps!r}")
    if record_every is not None and (not isinstance(record_every, int | np.integer)
                                     or record_every < 1):
        raise ValueError(f"record_every must be a positive int or None, got {record_every!r}")
