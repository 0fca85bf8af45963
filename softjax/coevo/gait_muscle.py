"""Gait-Muscle: co-evolve muscle attachment vertices and firing patterns on a fixed body.

Rieffel et al. 2014, section 3: the caterpillar with 10 muscles; two populations, gaits
(10 x (period, phase, duty)) and attachments (10 x (v1, v2)); per-locus mutation and
two-point crossover on each; a see-saw: gaits evolve first against a hand-picked set of
attachments, after 200 generations the current-best gait becomes the fixed reference
against which the attachments evolve, after another 200 the current-best attachments
become the reference for the gaits, and so on until 2000 generations of each. Fitness is
the distance travelled in 8000 steps. Material is fixed (`Material.best_guess()`).

Choices the paper leaves open (all config fields):

* Gait bounds: period 20..200 steps (1/3 s .. 3.3 s), phase 0..200 steps (a delay of up
  to one longest period), duty 0.1..0.9 (a muscle always on or always off is no gait).
* Initial reference gait: `gait.peristaltic`, a tail-to-head peristaltic wave with
  a 60-step period and duty 0.5, both sides in step. It is used only if the attachments
  evolve first (`first="attachments"`); otherwise the first reference gait is evolved.
* Initial attachments population: random surface-vertex pairs ("random", the default, so
  that any symmetry that emerges is not inherited), or the hand-placed layout as
  individual 0 and random pairs for the rest ("initial").
* Attachment mutation: a mutated end walks to a neighbouring surface vertex ("neighbour",
  the small step that matches Gaussian per-locus mutation of the gaits) or jumps to any
  surface vertex ("surface"). A muscle whose two ends meet is inactive.
* Population 40 (the paper gives 40 for gait-material, whose scheme "is identical"),
  2 elites, tournaments of 3, crossover rate 0.5, per-locus mutation rate 0.1 with a
  standard deviation of 0.1 of the range, reflected into bounds.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import ClassVar, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from softjax import compiler, physics, sharding
from softjax import gait as gaitlib
from softjax import mesh as meshlib
from softjax.coevo import fitness as fitnesslib
from softjax.coevo import operators as ops
from softjax.coevo import schemes, strategy

__all__ = ["ATTACHMENT_INITS", "ATTACHMENT_MUTATIONS", "Body", "Config", "FIRST", "FITNESSES",
           "NUM_MUSCLES", "SCHEME", "SIM", "State", "best", "body", "evaluations_per_generation",
           "evolving_at", "init", "make_generation", "num_generations", "record", "robot",
           "run_generation", "strategies"]

NUM_MUSCLES = 10
FIRST = ("gait", "attachments")
ATTACHMENT_MUTATIONS = ("neighbour", "surface")
ATTACHMENT_INITS = ("random", "initial")
FITNESSES = ("distance", "forward_distance", "steady")

SIM = schemes.GAIT_SIM
"""The simulator settings of the gait schemes (`schemes.GAIT_SIM`)."""

@dataclasses.dataclass(frozen=True)
class Config:
    """Gait-Muscle settings; defaults are the paper's where it gives them; `sim` is `SIM`.

    Dynamic fields (`DYNAMIC`) are passed to the compiled generation as traced values, so
    changing them does not recompile; every other field is static.
    """

    DYNAMIC: ClassVar[tuple[str, ...]] = (
        "mutation_rate", "mutation_scale", "crossover_rate", "attachment_mutation_rate",
    )

    population: int = 40
    generations_each: int = 2000
    switch_every: int = 200
    first: str = "gait"
    steps: int = 8000
    resolution: str = "low"
    period_min: float = gaitlib.PERIOD_MIN
    period_max: float = gaitlib.PERIOD_MAX
    duty_min: float = gaitlib.DUTY_MIN
    duty_max: float = gaitlib.DUTY_MAX
    mutation_rate: float = 0.1
    mutation_scale: float = 0.1
    boundary: str = "reflect"
    crossover_rate: float = 0.5
    attachment_mutation: str = "neighbour"
    attachment_mutation_rate: float = 0.1
    attachment_init: str = "random"
    num_elites: int = 2
    selection: str = "tournament"
    tournament_size: int = 3
    fitness: str = "distance"
    sim: physics.SimConfig = SIM

    def __post_init__(self):
        schemes.check_gait_ga(self, FITNESSES)
        schemes.check_positive_int("generations_each", self.generations_each)
        schemes.check_positive_int("switch_every", self.switch_every)
        schemes.check_choice("first", self.first, FIRST)
        schemes.check_choice("resolution", self.resolution, meshlib.RESOLUTIONS)
        schemes.check_choice("attachment_mutation", self.attachment_mutation,
                             ATTACHMENT_MUTATIONS)
        schemes.check_choice("attachment_init", self.attachment_init, ATTACHMENT_INITS)
        schemes.check_range("attachment_mutation_rate", self.attachment_mutation_rate, 0.0, 1.0)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class State:
    """Everything a run needs to continue exactly (P = population, M = 10 muscles).

    Attributes:
        key: `u32[2]` key data.
        generation: `i32[]` generations done.
        evaluations: `i32[]` rollouts done.
        gait: the gaits' GA (`strategy.GAState`): `population` `f32[P, M, 3]` (period,
            phase, duty) to evaluate next, the fitness and best of its last evaluation.
        attachment: the attachments' GA: `population` `i32[P, M, 2]` vertex pairs.
        ref_gait, ref_attachment: the references the other population is evaluated with.
    """

    key: jax.Array
    generation: jax.Array
    evaluations: jax.Array
    gait: strategy.GAState
    attachment: strategy.GAState
    ref_gait: jax.Array
    ref_attachment: jax.Array


class Body(NamedTuple):
    """Host-built arrays of the fixed body, passed to the compiled generation."""

    mesh: meshlib.TetMesh
    surface: jax.Array  # i32[S] surface vertices, the candidate attachment points
    neighbours: jax.Array  # i32[V, D] surface neighbours (padded with -1)
    num_neighbours: jax.Array  # i32[V]
    initial: jax.Array  # i32[M, 2] hand-placed attachments


@functools.lru_cache(maxsize=8)
def body(resolution: str) -> Body:
    """The caterpillar at `resolution`, on the ground, with its attachment tables (cached)."""
    mesh = meshlib.place_on_ground(meshlib.caterpillar(resolution))
    surface = meshlib.surface_vertices(mesh)
    table, counts = ops.neighbour_table(mesh.edges, mesh.max_vertices, vertices=surface,
                                        edge_mask=mesh.edge_mask)
    return Body(mesh, jnp.asarray(surface, jnp.int32), jnp.asarray(table),
                jnp.asarray(counts), jnp.asarray(meshlib.gait_muscle_initial(mesh), jnp.int32))


def _bounds(cfg: Config):
    return gaitlib.bounds(NUM_MUSCLES, cfg.period_min, cfg.period_max, cfg.duty_min,
                          cfg.duty_max)


def num_generations(config: Config) -> int:
    """Total generations: `generations_each` of each population."""
    return 2 * config.generations_each


def evolving_at(generation, config: Config):
    """Which population evolves at `generation`: 0 gaits, 1 attachments (traceable)."""
    first = FIRST.index(config.first)
    return (generation // config.switch_every + first) % 2


def init(key, config: Config) -> State:
    """A fresh run: random gaits, attachments per `config.attachment_init`."""
    b = body(config.resolution)
    key_gait, key_attach, key_run = jax.random.split(jax.random.wrap_key_data(
        schemes.key_data(key)), 3)
    lower, upper = _bounds(config)
    gaits = gaitlib.uniform(key_gait, config.population, lower, upper)
    pick = jax.random.randint(key_attach, (config.population, NUM_MUSCLES, 2), 0,
                              b.surface.shape[0])
    attachments = b.surface[pick]
    if config.attachment_init == "initial":
        attachments = attachments.at[0].set(b.initial)
    ref_gait = gaitlib.peristaltic(b.mesh, b.initial)
    return State(
        key=jax.random.key_data(key_run),
        generation=jnp.int32(0),
        evaluations=jnp.int32(0),
        gait=strategy.init_state(gaits, best=ref_gait),
        attachment=strategy.init_state(attachments, best=b.initial),
        ref_gait=ref_gait,
        ref_attachment=b.initial,
    )


def strategies(b: Body, cfg: Config, params: dict):
    """`(gait GA, its GAParams, attachment GA, its GAParams)`: `schemes.real_ga` on the
    gaits; the attachments cross over the same way, and a mutated end walks to a
    neighbouring surface vertex or jumps to any (`attachment_mutation`)."""
    gait_ga = schemes.real_ga(cfg, *_bounds(cfg))
    if cfg.attachment_mutation == "neighbour":
        mutate = lambda k, x, p: ops.neighbour_mutation(k, x, p.mutation_rate, b.neighbours,
                                                        b.num_neighbours)
    else:
        mutate = lambda k, x, p: ops.candidate_mutation(k, x, p.mutation_rate, b.surface)
    attachment_ga = dataclasses.replace(gait_ga, mutate=mutate)
    return (gait_ga, schemes.ga_params(params), attachment_ga,
            schemes.ga_params(params, mutation_rate="attachment_mutation_rate"))


def _generation(state: State, b: Body, params: dict, cfg: Config):
    g = state.generation
    evolving = evolving_at(g, cfg)
    evolve_gait = evolving == 0
    # See-saw: at a switch, the population that has been evolving hands its current best
    # to the other as the fixed reference.
    switched = (g > 0) & (g % cfg.switch_every == 0)
    ref_gait = jnp.where(switched & ~evolve_gait, state.gait.best, state.ref_gait)
    ref_attachment = jnp.where(switched & evolve_gait, state.attachment.best,
                               state.ref_attachment)
    gait_ga, gait_params, attachment_ga, attachment_params = strategies(b, cfg, params)
    key, key_gait, key_attach = jax.random.split(jax.random.wrap_key_data(state.key), 3)
    gaits, _ = gait_ga.ask(key_gait, state.gait, gait_params)
    attachments, _ = attachment_ga.ask(key_attach, state.attachment, attachment_params)

    # Evaluate: the evolving population against the other's reference, in one batch.
    pairs = jnp.where(evolve_gait, ref_attachment[None], attachments)
    evaluated_gaits = jnp.where(evolve_gait, gaits, ref_gait[None])
    material = physics.Material.best_guess().as_array()
    materials = jnp.broadcast_to(material, (cfg.population, material.shape[-1]))
    centroid, failed = schemes.simulate_gaits(b.mesh, pairs, evaluated_gaits, materials,
                                              cfg.steps, cfg.sim)
    fitness = ops.sanitize_fitness(jax.vmap(getattr(fitnesslib, cfg.fitness))(centroid, failed))

    # Tell both (breeding is cheap beside the rollouts); keep the evolving one's.
    told_gait = gait_ga.tell(key_gait, gaits, fitness, state.gait, gait_params)
    told_attachment = attachment_ga.tell(key_attach, attachments, fitness, state.attachment,
                                         attachment_params)
    pick = lambda keep_new: lambda new, old: jnp.where(keep_new, new, old)
    gait_state = jax.tree.map(pick(evolve_gait), told_gait, state.gait)
    attachment_state = jax.tree.map(pick(~evolve_gait), told_attachment, state.attachment)

    evaluations = state.evaluations + cfg.population
    new_state = State(
        key=jax.random.key_data(key),
        generation=g + 1,
        evaluations=evaluations,
        gait=gait_state,
        attachment=attachment_state,
        ref_gait=ref_gait,
        ref_attachment=ref_attachment,
    )
    lower, upper = _bounds(cfg)
    positions = b.mesh.vertices[attachments]  # [P, M, 2, 3] rest positions, m
    metrics = {
        "generation": g,
        "evolving": evolving,
        "switched": switched,
        "fitness": fitness,
        **schemes.population_stats(fitness, ""),
        **schemes.population_stats(gait_state.fitness, "gait_"),
        **schemes.population_stats(attachment_state.fitness, "attachment_"),
        "best_gait": gait_state.best,
        "best_attachment": attachment_state.best,
        "ref_gait": ref_gait,
        "ref_attachment": ref_attachment,
        "gait_diversity": ops.mean_pairwise_distance(gaits, lower, upper),
        "attachment_diversity": ops.mean_pairwise_distance(positions),
        "evaluations": evaluations,
    }
    return new_state, metrics


_compiled = compiler.jit(_generation, static_argnames=("cfg",))


def make_generation(config: Config):
    """The compiled `generation(state) -> (state, metrics)` for `config`.

    Metrics: `generation`, `evolving` (0 gaits, 1 attachments), `switched` (a see-saw
    switch happened at the start of this generation), `fitness` `f32[P]` of the evaluated
    population and its `best`/`mean`/`median`/`failed`; the same per population
    (`gait_*`, `attachment_*`, each from its last evaluation); `best_gait`,
    `best_attachment`, `ref_gait`, `ref_attachment`; `gait_diversity` (mean pairwise
    distance of the gaits scaled to their bounds), `attachment_diversity` (mean pairwise
    distance of the attachment points, m); `evaluations` so far.
    """
    b = body(config.resolution)
    static, params = schemes.static_part(config), schemes.dynamic_part(config)
    return lambda state: _compiled(sharding.replicate(state), b, params, cfg=static)


def run_generation(state: State, config: Config):
    """One generation with `wall_seconds` (host time of the compiled call) in the metrics."""
    return schemes.timed(make_generation(config), state)


def best(state: State, config: Config) -> dict:
    """The best robot of the last evaluation, printable and exportable (host).

    It is the evolving population's best with the other population's reference.
    """
    if int(state.generation) == 0:
        gait, pairs, fit, evolving = state.ref_gait, state.ref_attachment, -np.inf, None
    else:
        evolving = FIRST[int(evolving_at(int(state.generation) - 1, config))]
        if evolving == "gait":
            gait, pairs, fit = state.gait.best, state.ref_attachment, state.gait.best_fitness
        else:
            gait, pairs, fit = (state.ref_gait, state.attachment.best,
                                state.attachment.best_fitness)
    return {
        "scheme": "gait_muscle",
        "generation": int(state.generation),
        "evolving": evolving,
        "fitness": float(fit),
        "resolution": config.resolution,
        "gait": gaitlib.to_table(gait),
        "attachments": np.asarray(pairs).tolist(),
    }


def robot(best: dict, config: Config) -> schemes.Robot:
    """A `best(state, config)` dict as the robot its fitness was scored as."""
    return schemes.Robot(body(config.resolution).mesh, physics.Material.best_guess(),
                         gaitlib.to_muscles(best["attachments"], gaitlib.from_table(best["gait"])),
                         None, config.sim, config.steps, getattr(fitnesslib, config.fitness))


def evaluations_per_generation(config: Config) -> int:
    """One population (the evolving one) against the other's reference."""
    return config.population


def record(metrics: dict, config: Config) -> dict:
    """The mesh of the generation, for its record."""
    return {"resolution": config.resolution}


SCHEME = schemes.Scheme(
    name="gait_muscle", Config=Config, init=init, make_generation=make_generation,
    run_generation=run_generation, best=best, num_generations=num_generations, robot=robot,
    evaluations_per_generation=evaluations_per_generation, record=record,
    populations=("gait_", "attachment_"), run_length_fields=("generations_each",),
    mesh_fields={"resolution": "resolution"},
    plots=schemes.Plots(switch_column="evolving", switch_label="see-saw switch"))
