"""Rolling bodies out: `simulate` (one body; under `jax.vmap` its batching rule runs the
population path), `simulate_population` (a population sharing one mesh, population
innermost, in cache-sized batches) and `simulate_bodies` (differently shaped bodies as one
disjoint mesh, laid out by `softjax.physics.packing`).

All of them build a `Model` with `softjax.physics.model.init` and run the same scan of
`solver.step` (`_rollout`), recording centroids and, optionally, positions.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from softjax.mesh.tetmesh import TetMesh
from softjax.physics.model import centroid, colour, init, resolved_config
from softjax.physics.packing import disjoint_union, pack_bodies, packed_size
from softjax.physics.solver import step
from softjax.physics.types import (
    MATERIAL_BOUNDS,
    Material,
    Model,
    Muscles,
    Rollout,
    SimConfig,
    SimState,
    StiffnessCycle,
)
from softjax.physics.validate import check_muscles, check_steps

__all__ = ["BATCH_STATE_BYTES", "pad_with_first", "padded_size", "population_batch",
           "simulate", "simulate_bodies", "simulate_population"]


def _rollout(model: Model, state: SimState, num_steps: int, record_every: int | None):
    c0 = centroid(model, state.positions)

    def one(state, _):
        state = step(model, state)
        return state, centroid(model, state.positions)

    frames = None
    if record_every is None:
        state, cs = jax.lax.scan(one, state, None, length=num_steps)
    else:
        num_frames = num_steps // record_every

        def chunk(state, _):
            state, cs = jax.lax.scan(one, state, None, length=record_every)
            return state, (cs, state.positions)

        x0 = state.positions
        state, (cs, frames) = jax.lax.scan(chunk, state, None, length=num_frames)
        cs = cs.reshape((-1,) + cs.shape[2:])
        frames = jnp.concatenate([x0[None], frames], 0)  # [F, V, 3, P]
        rest = num_steps - num_frames * record_every
        if rest:
            state, cs_rest = jax.lax.scan(one, state, None, length=rest)
            cs = jnp.concatenate([cs, cs_rest], 0)
    centroids = jnp.concatenate([c0[None], cs], 0)  # [S + 1, P, 3]
    return Rollout(
        centroid=jnp.moveaxis(centroids, 1, 0),
        positions=jnp.moveaxis(state.positions, -1, 0),
        velocities=jnp.moveaxis(state.velocities, -1, 0),
        failed=state.failed,
        frames=None if frames is None else jnp.moveaxis(frames, -1, 0),
    )


def simulate(
    mesh: TetMesh,
    material: Material,
    num_steps: int,
    muscles: Muscles | None = None,
    stiffness_cycle: StiffnessCycle | None = None,
    config: SimConfig = SimConfig(),
    initial_velocity=None,
    record_every: int | None = None,
) -> Rollout:
    """Simulate one robot for `num_steps` frames; returns centroids and the final state.

    Pure, jittable, differentiable and vmappable (over meshes of one padded shape, materials,
    muscles). Memory does not grow with `num_steps` beyond the centroids (and `frames` when
    `record_every` is set). `num_steps` and `record_every` are static under `jit`.
    `jax.vmap` over materials, muscles or initial velocities (one shared mesh) runs
    `simulate_population`, the population innermost: the idiomatic
    `jax.jit(jax.vmap(...))` is the fast path (`_batchable`). Reverse-mode gradients work
    through it, vmapped or not; forward mode (`jax.jvp`) does not.

    Args:
        mesh: one TetMesh (padded or not), placed where it starts (see
            `mesh.place_on_ground`).
        material: `Material` with scalar leaves.
        num_steps: frames of `config.dt` (static).
        muscles: optional `Muscles` (leaves `[M]`, pairs `[M, 2]`).
        stiffness_cycle: optional `StiffnessCycle`.
        config: `SimConfig`.
        initial_velocity: optional `f[3]` or `f[V, 3]`, m/s.
        record_every: record the positions every this many steps (static), or None.

    Example:
        >>> sim = jax.jit(physics.simulate, static_argnames=("num_steps", "record_every"))
        >>> batch = jax.vmap(sim, in_axes=(None, 0, None))  # over materials
    """
    check_steps(num_steps, record_every)
    for n in MATERIAL_BOUNDS:
        if jnp.ndim(getattr(material, n)) != 0:
            raise ValueError(f"simulate takes one body: material.{n} must be a scalar, got shape "
                             f"{jnp.shape(getattr(material, n))} (use jax.vmap or "
                             f"simulate_population for a batch)")
    if muscles is not None:
        check_muscles(muscles, mesh, batched=False)
    if initial_velocity is not None:
        iv = jnp.asarray(initial_velocity)
        if iv.shape not in ((3,), (mesh.vertices.shape[0], 3)):
            raise ValueError(f"initial_velocity has shape {iv.shape}; expected (3,) or "
                             f"({mesh.vertices.shape[0]}, 3)")
    # A config of host values is a constant of the computation (a cache key, folded in by
    # XLA); one traced under a caller's jit travels with the arrays.
    traced = any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree.leaves(config))
    args = (mesh, material, muscles, stiffness_cycle, initial_velocity,
            config if traced else None)
    leaves, tree = jax.tree.flatten(args)
    counts = tuple(len(jax.tree.leaves(a)) for a in args)
    return _batchable(num_steps, record_every, None if traced else config, tree,
                      counts)(*leaves)


@functools.lru_cache(maxsize=64)
def _batchable(num_steps: int, record_every: int | None, static_config: SimConfig | None,
               tree, counts):
    """`simulate`'s function of the flat leaves of `(mesh, material, muscles, cycle,
    initial_velocity, config)` (structure `tree`, `counts` leaves per argument; config None
    there when it is `static_config`) for these static settings, with a batching rule and
    the plain reverse-mode derivative.

    Under `jax.vmap` over materials, muscles or initial velocities (mesh and stiffness cycle
    shared), the rule runs `simulate_population`, bodies innermost: the numbers of batching
    the plain code (tested), several times faster on a CPU. A batched mesh or cycle
    (different bodies), or a batched config value, is batched as JAX would batch the plain
    code. `custom_vmap` has no
    reverse mode of its own, so a `custom_vjp` gives it the plain code's: gradients, of a
    vmapped simulate too, are the plain code's (forward mode, `jax.jvp`, is not available).
    The derivative works on flat leaves, so that no `Material` is built from cotangents.
    """
    bounds = np.cumsum((0,) + counts)

    def one(*leaves):
        mesh, material, muscles, cycle, initial_velocity, config = jax.tree.unflatten(tree,
                                                                                      leaves)
        config = static_config if config is None else config
        model, state = init(mesh, material, muscles, cycle, config, initial_velocity)
        out = _rollout(model, state, num_steps, record_every)
        return jax.tree.map(lambda a: a[0], out)

    batched_one = jax.custom_batching.custom_vmap(one)

    @batched_one.def_vmap
    def rule(axis_size, in_batched, *leaves):
        flags = [in_batched[bounds[i]:bounds[i + 1]] for i in range(6)]
        if any(flags[0]) or any(flags[3]) or any(flags[5]):  # different meshes, cycles or
            # settings per body: JAX's batching of the plain code
            axes = tuple(0 if b else None for b in in_batched)
            out = jax.vmap(one, in_axes=axes)(*leaves)
            return out, jax.tree.map(lambda _: True, out)
        leaves = list(leaves)
        if any(flags[2]):  # muscles: simulate_population takes all of them batched or none
            for i in range(bounds[2], bounds[3]):
                if not in_batched[i]:
                    leaves[i] = jnp.broadcast_to(leaves[i], (axis_size,) + jnp.shape(leaves[i]))
        mesh, material, muscles, cycle, velocity, config = jax.tree.unflatten(tree, leaves)
        config = static_config if config is None else config
        if velocity is not None and any(flags[4]):  # unambiguous per-body shape [P, V, 3]
            v = jnp.asarray(velocity)
            velocity = jnp.broadcast_to(v[:, None, :] if v.ndim == 2 else v,
                                        (axis_size, mesh.vertices.shape[0], 3))
        out = simulate_population(mesh, material, num_steps, muscles, cycle, config,
                                  velocity, record_every, num_bodies=axis_size)
        return out, jax.tree.map(lambda _: True, out)

    @jax.custom_vjp
    def run(*leaves):
        return batched_one(*leaves)

    def forward(*leaves):
        return jax.vjp(one, *leaves)

    def backward(pullback, cotangent):
        return pullback(cotangent)

    run.defvjp(forward, backward)
    return run


def simulate_population(
    mesh: TetMesh,
    material: Material,
    num_steps: int,
    muscles: Muscles | None = None,
    stiffness_cycle: StiffnessCycle | None = None,
    config: SimConfig = SimConfig(),
    initial_velocity=None,
    record_every: int | None = None,
    num_bodies: int | None = None,
    batch_size: int | None = None,
) -> Rollout:
    """Simulate a population of bodies that share one mesh, the population innermost.

    The same result as `jax.vmap(simulate)` over materials and muscles (tested), laid out so
    that it runs several times faster on a CPU. The population size is taken from the
    material's or the muscles' leading axis (or `num_bodies`).

    Args:
        mesh: the shared (unbatched) TetMesh.
        material: `Material` with leaves `f[P]` (or scalars, shared).
        num_steps: frames to simulate (static).
        muscles: optional `Muscles` with leaves `[P, M]`, pairs `[P, M, 2]` (or unbatched).
        stiffness_cycle, config, initial_velocity, record_every: as in `simulate`.
        batch_size: bodies simulated at once (static; more than the population pads it
            with copies of its first body); None picks `population_batch`, which keeps a
            batch's state within the L2 cache and fills the vector width. The numbers
            depend on it only to float rounding.

    Returns:
        A `Rollout` whose fields have a leading axis `P`.
    """
    check_steps(num_steps, record_every)
    if num_bodies is None:
        sizes = [jnp.shape(getattr(material, n))[0] for n in MATERIAL_BOUNDS
                 if jnp.ndim(getattr(material, n))]
        if muscles is not None and muscles.pairs.ndim == 3:
            sizes.append(muscles.pairs.shape[0])
        if not sizes:
            raise ValueError("simulate_population: give batched materials or muscles, or "
                             "num_bodies")
        if len(set(sizes)) != 1:
            raise ValueError(f"simulate_population: population sizes disagree: {sizes}")
        num_bodies = sizes[0]
    if muscles is not None:
        check_muscles(muscles, mesh, batched=muscles.pairs.ndim == 3)
    if batch_size is None:
        batch_size = population_batch(mesh, num_bodies, mesh.vertices.dtype)
    elif not isinstance(batch_size, int | np.integer) or batch_size < 1:
        raise ValueError(f"batch_size must be a positive int or None (automatic), got "
                         f"{batch_size!r}")

    def run(count, material, muscles, initial_velocity):
        model, state = init(mesh, material, muscles, stiffness_cycle, config, initial_velocity,
                            num_bodies=count)
        return _rollout(model, state, num_steps, record_every)

    if batch_size == num_bodies:
        return run(num_bodies, material, muscles, initial_velocity)
    return _in_batches(run, (material, muscles, initial_velocity), _batched_leaves(
        material, muscles, initial_velocity, num_bodies, mesh.vertices.shape[0]),
        num_bodies, int(batch_size))


# Where the arrays one substep reads and writes (x, v and x before the substep, 3 x V x 3 x P
# floats) outgrow a core's L2 cache (1 MiB on the project's machine), throughput per tet
# falls (`python -m bench.scaling` measures it). Larger populations run in batches whose
# state stays under this budget, one after another.
BATCH_STATE_BYTES = 1 << 20


def population_batch(mesh: TetMesh, num_bodies: int, dtype=jnp.float32) -> int:
    """How many bodies of `mesh` `simulate_population` simulates at once: all of them while
    their state fits `BATCH_STATE_BYTES`, else equal batches that do; from 8 bodies a
    multiple of 8 (the CPU's vector width in floats), and at least 16 where the budget holds
    16, the population padded with copies of its first body. A population that does not
    fill its last vector, 12 bodies say, runs every kernel's tail one body at a time, and one
    of exactly one vector (8) is compiled worse than two: 8 and 12 bodies each took longer
    than 16 (BENCHMARKS.md, "The Gauss-Seidel pass")."""
    per_body = 3 * mesh.vertices.shape[0] * 3 * jnp.dtype(dtype).itemsize
    largest = max(8, BATCH_STATE_BYTES // per_body // 8 * 8)
    if num_bodies < 8:
        return num_bodies
    if num_bodies <= largest:
        return min(padded_size(max(num_bodies, 16), 8), largest)
    batches = padded_size(num_bodies, largest) // largest
    return padded_size(padded_size(num_bodies, batches) // batches, 8)


def padded_size(size: int, multiple: int) -> int:
    """The smallest multiple of `multiple` that holds `size` members."""
    return -(-size // multiple) * multiple


def pad_with_first(x, pad: int):
    """`x` with `pad` copies of its first member appended along the leading axis (padding
    that can be cut off again: every member is a real one)."""
    if pad == 0:
        return x
    return jnp.concatenate([x, jnp.repeat(x[:1], pad, axis=0)], axis=0)


def _batched_leaves(material, muscles, initial_velocity, num_bodies: int, num_vertices: int):
    """Which leaves of `(material, muscles, initial_velocity)` carry the population axis (the
    same reading of shapes as `init`)."""
    mat = Material(*(jnp.ndim(getattr(material, n)) == 1 for n in MATERIAL_BOUNDS))
    mus = None if muscles is None else jax.tree.map(lambda _: muscles.pairs.ndim == 3, muscles)
    iv = None
    if initial_velocity is not None:
        shape = jnp.shape(initial_velocity)
        iv = len(shape) == 3 or (len(shape) == 2 and shape != (num_vertices, 3))
    return mat, mus, iv


def _in_batches(run, inputs, batched, num_bodies: int, batch: int) -> Rollout:
    """`run(batch, *inputs)` over the population in batches of `batch` bodies, one after another
    (`lax.map`): the population is padded with copies of body 0 to whole batches, and the
    padding is cut from the results."""
    total = padded_size(num_bodies, batch)
    num = total // batch

    def split(leaf, is_batched):
        if not is_batched:
            return None
        leaf = pad_with_first(jnp.asarray(leaf), total - num_bodies)
        return leaf.reshape((num, batch) + leaf.shape[1:])

    parts = jax.tree.map(split, inputs, batched)
    shared = jax.tree.map(lambda leaf, b: None if b else leaf, inputs, batched)

    def one(part):
        merged = jax.tree.map(lambda s, q, b: q if b else s, shared, part, batched,
                              is_leaf=lambda a: a is None)
        return run(batch, *merged)

    out = jax.lax.map(one, parts)
    return jax.tree.map(lambda a: a.reshape((total,) + a.shape[2:])[:num_bodies], out)


def simulate_bodies(
    meshes: TetMesh,
    material: Material,
    num_steps: int,
    stiffness_cycle: StiffnessCycle | None = None,
    config: SimConfig = SimConfig(),
    record_every: int | None = None,
    max_tets: int | None = None,
    max_vertices: int | None = None,
) -> Rollout:
    """Simulate `B` differently shaped bodies (a stacked batch of padded meshes of one
    shape, e.g. grown bodies) with one material; returns a `Rollout` with leading axis `B`.

    The same numbers as `jax.vmap(simulate, in_axes=(0, None, None))` (to float rounding),
    much faster: the bodies are laid side by side as one disjoint mesh
    (`disjoint_union`), so every gather and scatter indexes one array instead of a batch
    of them (XLA CPU runs a batched scatter an order of magnitude slower than a flat one).
    Each body keeps its own centroid and failure flag: a body that fails is frozen alone.

    Args:
        meshes: a stacked `TetMesh` (leaves with a leading axis `B`), placed where they
            start (each body by itself; they never touch, whatever their positions).
        material: `Material` with scalar leaves, shared.
        num_steps, stiffness_cycle, config, record_every: as for `simulate`.
        max_tets, max_vertices: give both to pack the bodies' real rows into that many
            slots (`pack_bodies`) instead of laying out every body at the padded size: the
            cost follows the real tets. The packed mesh is coloured in `jit` (solver "auto"
            runs "hybrid"; "gauss_seidel" is refused). A body past the budget, and every
            body after it, is not simulated and comes back failed (concrete input over the
            budget raises instead); `packed_size` gives the budget that fits a batch.
    """
    check_steps(num_steps, record_every)
    if meshes.vertices.ndim != 3:
        raise ValueError(f"simulate_bodies takes a stacked batch of meshes (vertices "
                         f"[B, V, 3]), got vertices of shape {meshes.vertices.shape}")
    for n in MATERIAL_BOUNDS:
        if jnp.ndim(getattr(material, n)) != 0:
            raise ValueError(f"simulate_bodies shares one material: material.{n} must be a "
                             f"scalar, got shape {jnp.shape(getattr(material, n))}")
    b, v = meshes.vertices.shape[:2]
    if max_tets is not None or max_vertices is not None:
        return _simulate_packed(meshes, material, num_steps, stiffness_cycle, config,
                                record_every, max_tets, max_vertices)
    # resolved before the bodies are laid side by side, as `simulate` resolves one body: each
    # body coloured alone (the tables' shapes then do not depend on the batch), and an "auto"
    # that colours them runs "hybrid" as it does there
    config = resolved_config(config, meshes.tet_colours is not None)
    if meshes.tet_colours is None:
        meshes = jax.vmap(colour)(meshes)
    model, state = init(disjoint_union(meshes), material, None, stiffness_cycle, config,
                        segments=b)
    state = dataclasses.replace(state, failed=jnp.zeros((b,), bool))
    out = _rollout(model, state, num_steps, record_every)
    per_body = lambda a: a.reshape((b, v) + a.shape[1:])  # [B V, 3] -> [B, V, 3]
    return out._replace(
        positions=per_body(out.positions[0]), velocities=per_body(out.velocities[0]),
        frames=None if out.frames is None else jnp.moveaxis(
            out.frames[0].reshape((-1, b, v, 3)), 1, 0))


def _simulate_packed(meshes, material, num_steps, stiffness_cycle, config, record_every,
                     max_tets, max_vertices) -> Rollout:
    if max_tets is None or max_vertices is None:
        raise ValueError(f"simulate_bodies packs with both max_tets and max_vertices, got "
                         f"max_tets={max_tets!r}, max_vertices={max_vertices!r}")
    if config.solver == "gauss_seidel":
        raise ValueError("simulate_bodies(max_tets=...) colours the packed bodies in jit, "
                         "which can miss rows: use solver 'auto' or 'hybrid', not "
                         "'gauss_seidel'")
    if not isinstance(meshes.tet_mask, jax.core.Tracer):
        tets, verts = packed_size(meshes)
        if tets > max_tets or verts > max_vertices:
            raise ValueError(f"the {meshes.vertices.shape[0]} bodies hold {tets} real tets and "
                             f"{verts} vertices, over the budget max_tets={max_tets}, "
                             f"max_vertices={max_vertices} (packed_size gives the budget)")
    b, v = meshes.vertices.shape[:2]
    packed, vertex_body, tet_body, slot, fits = pack_bodies(meshes, max_tets, max_vertices)
    model, state = init(packed, material, None, stiffness_cycle,
                        resolved_config(config, False), segments=b,
                        vertex_body=vertex_body, tet_body=tet_body)
    state = dataclasses.replace(state, failed=~fits)
    out = _rollout(model, state, num_steps, record_every)
    real = (meshes.vertex_mask & fits[:, None])[..., None]  # [B, V, 1]
    at = jnp.minimum(slot, max_vertices - 1)
    unpack = lambda a, rest: jnp.where(real, a[at], rest)  # [Vp, 3] -> [B, V, 3]
    frames = None
    if out.frames is not None:
        frames = jnp.where(real[:, None], jnp.moveaxis(out.frames[0][:, at], 1, 0),
                           meshes.vertices[:, None])
    return out._replace(positions=unpack(out.positions[0], meshes.vertices),
                        velocities=unpack(out.velocities[0], jnp.zeros_like(meshes.vertices)),
                        frames=frames)
