"""The best individual of a run as a simulatable robot, and its rollout.

Each scheme's registry entry turns its printable best (`Scheme.best`) into the robot it was
scored as (`Scheme.robot`: body, material, muscles or stiffness cycle, settings, fitness);
this module looks the entry up by name and rolls the robot out, as the scheme's evaluation
does, for the app's exports, viewers and replays.
"""

from __future__ import annotations

import functools

import jax

from softjax import compiler, physics
from softjax.coevo import SCHEMES
from softjax.coevo.schemes import Robot

__all__ = ["Robot", "best_robot", "rollout"]


def best_robot(name: str, best: dict, config) -> Robot:
    """The robot of scheme `name`'s best individual `best` (a `Scheme.best` dict, or a row of
    `generations.jsonl`)."""
    return SCHEMES[name].robot(best, config)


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
