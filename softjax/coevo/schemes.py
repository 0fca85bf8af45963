"""Machinery shared by the three co-design schemes (`gait_muscle`, `gait_material`,
`developmental`): the registry entry (`Scheme`, `Robot`, `Plots`), the static/dynamic split
of a config, host-side timing, population statistics and the batched gait evaluation.

Each scheme keeps all its state in one pytree of arrays and breeds with the GA of
`strategy` (init / ask / tell):

* `init(key, config) -> state`: the populations' GA states, the key data, the generation
  counter, the reference individuals and the schedule position. The state holds plain
  arrays only (key data, not key objects), so it checkpoints as it is, and resuming from a
  saved state reproduces the unbroken run.
* `make_generation(config) -> generation`, `generation(state) -> (state, metrics)`: ask each
  population, evaluate what it asked in one batched rollout, tell each its fitness. It is
  jit-compiled once per static part of the config (and, for gait-material, per mesh
  resolution) and reused: configs that differ only in dynamic fields (rates, scales:
  `Config.DYNAMIC`) share the compiled function.
* `run_generation(state, config) -> (state, metrics)`: the host wrapper that the app calls:
  schedule switches that change array shapes (a new mesh resolution) happen here, and the
  wall time of the jitted call is added to the metrics as `wall_seconds`.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Mapping
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from softjax import gait as gaitlib
from softjax import physics, sharding
from softjax.coevo import operators as ops
from softjax.coevo import strategy

__all__ = ["GAIT_SIM", "Plots", "Robot", "Scheme", "check_choice", "check_gait_ga",
           "check_positive_int", "check_range", "dynamic_part", "ga_params", "key_data",
           "population_stats", "real_ga", "simulate_gaits", "static_part", "timed", "wrap_key"]

GAIT_SIM = physics.presets.GAIT
"""The gait schemes' simulator settings (`physics.presets.GAIT`): contractile muscles."""


class Robot(NamedTuple):
    """One individual as a simulatable robot: everything its evaluation's rollout used.

    Attributes:
        mesh: the body, on the ground.
        material: its material (scalar leaves).
        muscles: its muscles (gait schemes) or None.
        cycle: the stiffness cycle (developmental) or None.
        sim: simulator settings.
        steps: the evaluation horizon, steps.
        score: `score(centroid f32[steps + 1, 3], failed) -> fitness`, the scheme's fitness.
    """

    mesh: Any
    material: physics.Material
    muscles: physics.Muscles | None
    cycle: physics.StiffnessCycle | None
    sim: physics.SimConfig
    steps: int
    score: Callable


class Plots(NamedTuple):
    """What the fitness plot of a run marks, as columns of its per-generation records.

    Attributes:
        switch_column: a schedule switch is a generation where this column changes.
        switch_label: the legend of those marks.
        annotate_column: a column whose value is written at each switch (or None).
        twin_column: a column drawn on a second axis when it varies (or None).
        twin_label: that axis' label (default: the column's name).
        extra: further plots of the run by name (`"materials"`).
    """

    switch_column: str
    switch_label: str
    annotate_column: str | None = None
    twin_column: str | None = None
    twin_label: str = ""
    extra: tuple[str, ...] = ()


class Scheme(NamedTuple):
    """A registry entry: everything the app and the tests need to know of a scheme.

    Attributes:
        name: the registry key.
        Config: the settings dataclass.
        init: `init(key, config) -> state`.
        make_generation: `make_generation(config) -> generation(state) -> (state, metrics)`.
        run_generation: `run_generation(state, config) -> (state, metrics)` with wall time.
        best: `best(state, config) -> dict`, the best individual in printable form.
        num_generations: `num_generations(config) -> int`, the run's length.
        robot: `robot(best, config) -> Robot`, a `best` dict as the robot it was scored as.
        evaluations_per_generation: `(config) -> int` rollouts of one generation.
        record: `record(metrics, config) -> dict` of scalars a generation's record adds to
            the metrics' own (the mesh, the best material, body sizes).
        populations: metric prefixes of the populations (`"gait_"`; `""` for one).
        run_length_fields: Config fields that only set how long a run lasts, so a finished
            run may be resumed with other values.
        mesh_fields: the app's `mesh.*` keys (`resolution`, `switches`, `switch_every`)
            mapped to the Config fields they set.
        plots: what the run's plots show (`Plots`).
    """

    name: str
    Config: type
    init: Callable[..., Any]
    make_generation: Callable[..., Callable]
    run_generation: Callable[..., tuple]
    best: Callable[..., dict]
    num_generations: Callable[..., int]
    robot: Callable[..., Robot]
    evaluations_per_generation: Callable[..., int]
    record: Callable[..., dict]
    populations: tuple[str, ...]
    run_length_fields: tuple[str, ...]
    mesh_fields: Mapping[str, str]
    plots: Plots

    def run(self, key, config, num_generations: int | None = None, state=None, callback=None):
        """Run from `init(key, config)` (or from `state`) up to `num_generations` in total.

        Returns:
            `(state, history)`: the final state and the host copies of every generation's
            metrics (empty when a `callback(state, metrics)` consumes them instead).
        """
        state = self.init(key, config) if state is None else state
        total = self.num_generations(config) if num_generations is None else num_generations
        history = []
        while int(state.generation) < total:
            state, metrics = self.run_generation(state, config)
            if callback is None:
                history.append(jax.device_get(metrics))
            else:
                callback(state, metrics)
        return state, history


# -------------------------------------------------------------------- configs
def static_part(config):
    """The config with its dynamic fields reset to their defaults: a hashable cache key.

    Traced code reads only static fields from it; dynamic ones come from `dynamic_part`.
    """
    defaults = {f.name: f.default for f in dataclasses.fields(config) if f.name in config.DYNAMIC}
    return dataclasses.replace(config, **defaults)


def dynamic_part(config) -> dict:
    """The dynamic fields as `f32` scalars, passed to the compiled generation as arguments."""
    return {name: jnp.float32(getattr(config, name)) for name in config.DYNAMIC}


def check_choice(name: str, value, choices):
    if value not in choices:
        raise ValueError(f"{name} must be one of {tuple(choices)}, got {value!r}")


def check_range(name: str, value, lo, hi):
    if not (isinstance(value, int | float) and lo <= value <= hi):
        raise ValueError(f"{name} must be a number in [{lo}, {hi}], got {value!r}")


def check_positive_int(name: str, value, minimum: int = 1):
    if not (isinstance(value, int) and not isinstance(value, bool) and value >= minimum):
        raise ValueError(f"{name} must be an int >= {minimum}, got {value!r}")


def check_gait_ga(config, fitnesses) -> None:
    """Validate the fields the two gait schemes share: the GA's (population, elites,
    selection, rates, boundary), the rollout's (`steps`, `fitness` in `fitnesses`) and the
    gait bounds. Raises a ValueError naming the field."""
    check_positive_int("population", config.population, 2)
    check_positive_int("steps", config.steps)
    check_positive_int("tournament_size", config.tournament_size)
    check_choice("boundary", config.boundary, ("clip", "reflect"))
    check_choice("selection", config.selection, ("tournament", "roulette"))
    check_choice("fitness", config.fitness, fitnesses)
    for name in ("mutation_rate", "crossover_rate"):
        check_range(name, getattr(config, name), 0.0, 1.0)
    check_range("mutation_scale", config.mutation_scale, 0.0, np.inf)
    if not 0 <= config.num_elites < config.population:
        raise ValueError(f"num_elites must be in [0, population), got {config.num_elites}")
    gaitlib.check_bounds(config.period_min, config.period_max, config.duty_min,
                         config.duty_max)


def real_ga(config, lower, upper):
    """The gait schemes' GA over a real genome within `(lower, upper)`: per-locus Gaussian
    mutation (reflected or clipped, `config.boundary`), two-point crossover, the config's
    elites and selection. Another genome swaps in its own `mutate`
    (`dataclasses.replace`)."""
    return strategy.GA(
        num_elites=config.num_elites, selection=config.selection,
        tournament_size=config.tournament_size,
        crossover=lambda k, x, y: ops.two_point_crossover(k, x, y)[0],
        mutate=lambda k, x, p: ops.gaussian_mutation(k, x, lower, upper, p.mutation_rate,
                                                     p.mutation_scale, config.boundary))


def ga_params(params: dict, mutation_rate: str = "mutation_rate") -> strategy.GAParams:
    """`GAParams` from a generation's traced dynamic fields (`dynamic_part`), the mutation
    rate read from the field `mutation_rate`."""
    return strategy.GAParams(params["crossover_rate"], params[mutation_rate],
                             params["mutation_scale"])


# -------------------------------------------------------------------- keys and timing
def key_data(key) -> jax.Array:
    """Raw `uint32` key data of a typed or raw key (what the state stores)."""
    key = jnp.asarray(key) if not isinstance(key, jax.Array) else key
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        return jax.random.key_data(key)
    return key


def wrap_key(data) -> jax.Array:
    return jax.random.wrap_key_data(data)


def timed(generation, state):
    """Call a compiled generation, wait for it, and add `wall_seconds` (host) to the metrics."""
    start = time.perf_counter()
    state, metrics = generation(state)
    jax.block_until_ready((state, metrics))
    metrics = dict(metrics)
    metrics["wall_seconds"] = np.float64(time.perf_counter() - start)
    return state, metrics


# -------------------------------------------------------------------- statistics
def population_stats(fitness, prefix: str) -> dict:
    """`{prefix}best / mean / median` of a population's fitness; failed ones are left out
    of the mean and median (NaN when all failed; best is then -inf)."""
    ok = jnp.isfinite(fitness)
    valid = jnp.where(ok, fitness, jnp.nan)
    return {
        f"{prefix}best": jnp.max(jnp.where(ok, fitness, -jnp.inf)),
        f"{prefix}mean": jnp.nanmean(valid),
        f"{prefix}median": jnp.nanmedian(valid),
        f"{prefix}failed": jnp.sum(~ok).astype(jnp.int32),
    }


# -------------------------------------------------------------------- gaits
def simulate_gaits(mesh, pairs, gaits, materials, num_steps: int, sim: physics.SimConfig):
    """Roll out a batch of muscle-driven robots on one mesh in one vmapped call.

    Args:
        mesh: one TetMesh, on the ground.
        pairs: `i32[B, M, 2]` attachment vertices (a muscle with both ends on one vertex is
            inactive).
        gaits: `f32[B, M, 3]` (period, phase, duty), steps.
        materials: `f32[B, 4]` in `physics.MATERIAL_BOUNDS` order.
        num_steps: static horizon.
        sim: simulator settings.

    Returns:
        `(centroid f32[B, num_steps + 1, 3], failed bool[B])`.
    """

    # simulate_population puts the batch on the innermost axis: the same numbers as
    # jax.vmap(physics.simulate) (tested in test_physics), several times faster on a CPU.
    # With several devices the batch is split over them (softjax.sharding).
    def run(pairs, gaits, materials):
        muscles = gaitlib.to_muscles(pairs, gaits)
        rollout = physics.simulate_population(mesh, physics.Material.from_array(materials),
                                              num_steps, muscles=muscles, config=sim)
        return rollout.centroid, rollout.failed

    return sharding.map_population(run, pairs, gaits, materials)
