"""The best individual of a run as a simulatable robot (a thin adapter over softjax.coevo).

The schemes' `best(state, config)` gives the best genome in printable form; to export and
render it the app needs the body, material, muscles or stiffness cycle and fitness that
its evaluation used. `softjax.coevo` does not expose that as one call yet, so it is put
together here from the schemes' public pieces (`gait_muscle.body`, `gait_material.body`,
`developmental.phenotype`, `softjax.coevo.fitness`), exactly as each scheme's generation
builds it.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from softjax import compiler, physics
from softjax.coevo import developmental, gait_material, gait_muscle
from softjax.coevo import fitness as fitnesslib
from softjax.mesh import TetMesh


@dataclasses.dataclass(frozen=True)
class Robot:
    """Everything one rollout of an individual needs.

    Attributes:
        mesh: the body, on the ground.
        material: its material (scalar leaves).
        muscles: its muscles (gait schemes) or None.
        cycle: the stiffness cycle (developmental) or None.
        sim: simulator settings.
        steps: the evaluation horizon, steps.
        score: `score(centroid f32[steps + 1, 3], failed) -> fitness`, the scheme's fitness.
    """

    mesh: TetMesh
    material: physics.Material
    muscles: physics.Muscles | None
    cycle: physics.StiffnessCycle | None
    sim: physics.SimConfig
    steps: int
    score: Callable


def _muscles(pairs, gait) -> physics.Muscles:
    pairs = jnp.asarray(pairs, jnp.int32)
    gait = jnp.asarray(gait, jnp.float32)
    # As schemes.simulate_gaits: a muscle with both ends on one vertex is inactive.
    return physics.Muscles(pairs=pairs, period=gait[:, 0], phase=gait[:, 1], duty=gait[:, 2],
                           active=pairs[:, 0] != pairs[:, 1])


def _gait_array(rows) -> np.ndarray:
    return np.array([[r["period"], r["phase"], r["duty"]] for r in rows], np.float32)


def best_robot(name: str, state, config, best: dict | None = None) -> Robot:
    """The robot of the scheme's best individual (`entry.best(state, config)`)."""
    if name == "gait_muscle":
        best = best or gait_muscle.best(state, config)
        body = gait_muscle.body(config.resolution)
        score = getattr(fitnesslib, config.fitness)
        return Robot(body.mesh, physics.Material.best_guess(),
                     _muscles(best["attachments"], _gait_array(best["gait"])), None,
                     config.sim, config.steps, score)
    if name == "gait_material":
        best = best or gait_material.best(state, config)
        mesh = gait_material.body(best["resolution"])
        material = physics.Material(**best["material"])
        score = getattr(fitnesslib, config.fitness)
        return Robot(mesh, material, _muscles(best["muscles"], _gait_array(best["gait"])),
                     None, config.sim, config.steps, score)
    if name == "developmental":
        best = best or developmental.best(state, config)
        last = max(int(state.generation) - 1, 0)
        grown = developmental.phenotype(np.asarray(best["genome"], np.int32), config, last)
        # Uncoloured: the solver colours it in jit, as in the scheme's evaluation
        # (developmental.simulate_grown).
        return Robot(grown.mesh, physics.Material.best_guess(), None, stiffness_cycle(config),
                     developmental.body_sim(config), config.steps, developmental_score(config))
    raise ValueError(f"unknown scheme {name!r}")


def stiffness_cycle(config) -> physics.StiffnessCycle:
    return physics.StiffnessCycle(period=float(config.cycle_period), low=config.cycle_low)


def developmental_score(config) -> Callable:
    return functools.partial(fitnesslib.cycle_distance, period=config.cycle_period,
                             filter=config.fitness_filter, window=config.fitness_window)


@functools.partial(compiler.jit, static_argnames=("num_steps", "record_every", "config"))
def _simulate(mesh, material, muscles, cycle, num_steps, record_every, config):
    return physics.simulate(mesh, material, num_steps, muscles=muscles, stiffness_cycle=cycle,
                            config=config, record_every=record_every)


def rollout(robot: Robot, steps: int | None = None, record_every: int | None = None):
    """Simulate `robot` for `steps` (default its horizon), recording every `record_every`.

    Returns:
        The `physics.Rollout` (host arrays) and the fitness of its first `robot.steps` steps
        (the evaluation horizon; None when the rollout is shorter).
    """
    steps = robot.steps if steps is None else int(steps)
    out = jax.device_get(_simulate(robot.mesh, robot.material, robot.muscles, robot.cycle,
                                   steps, record_every, robot.sim))
    fit = None
    if steps >= robot.steps:
        fit = float(robot.score(out.centroid[: robot.steps + 1], failed=out.failed))
    return out, fit
