"""float32 against float64: the solver moves displacements from where each frame began
(`solver.step`), so float32 keeps a substep's change, `h^2 g` and less, to rounding units of
the change rather than of a position: a resting body and a rollout follow float64 (and a
derivative through a landing: tests/test_gradient.py; docs/physics.md, "The solver")."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_muscles import random_gaits
from test_physics import column, rest_sag

from softjax import physics
from softjax.coevo import developmental
from softjax.lsystem import TABLE2, grow
from softjax.mesh import caterpillar, place_on_ground, translate
from softjax.mesh.shapes import box
from softjax.physics import presets

sim = jax.jit(physics.simulate, static_argnames=("num_steps", "record_every"))


def as_dtype(mesh, dtype):
    return dataclasses.replace(mesh, vertices=mesh.vertices.astype(dtype))


def in_float64(fn):
    with jax.enable_x64(True):
        return jax.tree.map(np.asarray, fn(jnp.float64))


def test_float32_rests_where_float64_does_at_eight_times_the_substeps():
    # Positions moved in float32 once rested 3 % off float64's sag at 96 substeps and 22 %
    # off at 192: a substep's change was a few rounding units of a position 0.4 m up.
    config = dataclasses.replace(physics.SimConfig(), substeps=8 * physics.SimConfig().substeps)
    sag = lambda dtype: rest_sag(as_dtype(column(0.1), dtype), 1.0, config, steps=120)
    sag32 = sag(jnp.float32)
    with jax.enable_x64(True):
        sag64 = sag(jnp.float64)
    assert sag64 > 0.004  # the column does sag
    assert sag32 == pytest.approx(sag64, rel=2e-3)


def _block(dtype):
    """Final positions of a dropped block."""
    block = as_dtype(translate(box(8, 2, 2, cell=0.1), [0.0, 0.0, 0.1]), dtype)
    return np.asarray(sim(block, physics.Material(1.0, 1.0, 0.5, 0.5), 60).positions)


def _caterpillars(dtype):
    """Final positions of three random gaits on the low caterpillar at `presets.GAIT`."""
    body = caterpillar("low")
    with jax.enable_x64(False):  # the same draw in both precisions
        muscles = random_gaits(body, 3, seed=3)
    muscles = jax.tree.map(
        lambda a: a.astype(dtype) if jnp.issubdtype(a.dtype, jnp.floating) else a, muscles)
    body = as_dtype(body, dtype)
    return np.asarray(jax.jit(jax.vmap(lambda m: physics.simulate(
        body, physics.Material.best_guess(), 240, muscles=m, config=presets.GAIT).positions))(
        muscles))


def _grown(dtype):
    """Final positions of Table 2's body grown 8 iterations, under the stiffness cycle."""
    with jax.enable_x64(False):  # the growth is written for 32-bit indices
        grown = jax.tree.map(np.asarray, grow(jnp.asarray(TABLE2), 8, 256).mesh)
    grown = developmental.colour_grown(dataclasses.replace(
        as_dtype(place_on_ground(grown), dtype), edge_colours=None, tet_colours=None))
    return np.asarray(sim(grown, physics.Material.best_guess(), 200,
                          stiffness_cycle=physics.StiffnessCycle(200.0, 0.8),
                          config=developmental.body_sim(developmental.Config(
                              sim=presets.GROWN))).positions)


# the grown body compiles its growth and a hybrid rollout twice (30 s): -m slow
@pytest.mark.parametrize("name", ["block", "caterpillar",
                                  pytest.param("grown", marks=pytest.mark.slow)])
def test_float32_rollouts_follow_float64(name):
    # Moved in positions, float32 drifted from float64 by 1e-5 (the block), 6e-6 (the
    # caterpillars, 240 frames) and 6e-5 m (the grown body) over these rollouts (a rounding
    # unit of a position 0.4 m up is 3e-8 m); moved in displacements, by 4e-7 to 1.6e-6 m.
    scene = {"block": _block, "caterpillar": _caterpillars, "grown": _grown}[name]
    f32, f64 = scene(jnp.float32), in_float64(scene)
    assert np.abs(f32 - f64).max() < 2e-6
