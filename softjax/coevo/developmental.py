"""Developmental: evolve face-encoding L-system grammars that grow soft bodies.

Rieffel et al. 2014, section 5.3: population 20, 50 % elitism, fitness-proportional
parents, 40 % of the offspring by (single-point) crossover and the rest by mutation, an
edit-distance diversity measure, 7 labels, growth for 20, 40 or 100 iterations, 500
generations. The body moves by stiffness cycling (`physics.StiffnessCycle()`: full
stiffness, then 80 %, period 200 steps); fitness is `fitness.cycle_distance` over 4000
steps (filtered per-cycle displacements, so toppling does not pay).

Diversity (docs/design.md, after the authors' later code), applied to the fitness used for
selection and elitism, not to the reported fitness: rank the population by fitness (best
first, ties by index). Of two genomes with equal fitness, the lower-ranked scores 0; of two
within `diversity_tolerance` (10 %) of each other's fitness (`|f_i - f_j| <= 0.1 *
min(|f_i|, |f_j|)`, each within 10 % of the other) and nearer in edit distance than
`diversity_factor` (3) times their rank gap, the lower-ranked scores 0. All pairs are
judged on the raw fitness at once. Failed rollouts keep -inf.

Options:

* `iteration_schedule="linear"`: the growth iterations rise linearly from
  `iterations_start` at generation 0 to `iterations` at the last generation (section 5.5's
  suggestion). The count is traced, so the schedule never recompiles.
* `trajectory="mean"` or `"max"`: fitness along the developmental trajectory (section 5.5,
  figure 17): each genome is also grown to `trajectory_stages - 1` intermediate stages,
  `ceil(j * n / S)` iterations for `j = 1 .. S` (`S = trajectory_stages`, `n` the current
  iterations, the last stage being `n` itself), every stage is evaluated, and the fitness
  is the mean or the max over the stages. It costs S rollouts per genome. "final" (the
  paper's setup) evaluates the fully grown body only.

An overflowed growth (more tets than `max_tets`) is evaluated as what fitted (docs/design.md).
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from softjax import compiler, lsystem, physics, sharding
from softjax.coevo import fitness as fitnesslib
from softjax.coevo import operators as ops
from softjax.coevo import schedules, schemes, strategy
from softjax.mesh import colouring

__all__ = ["Config", "GROWN_TET_SLACK", "ITERATION_SCHEDULES", "SCHEME", "SIM", "State",
           "TRAJECTORIES", "best", "body_sim", "colour_grown", "diversity_scores",
           "evaluations_per_generation", "ga", "init", "iterations_at", "make_generation",
           "num_generations", "pairwise_edit_distance", "phenotype", "record", "robot",
           "run_generation", "score", "simulate_grown", "stage_iterations", "stiffness_cycle"]

SIM = physics.presets.GROWN
"""The developmental scheme's simulator settings (`physics.presets.GROWN`)."""

ITERATION_SCHEDULES = ("fixed", "linear")
TRAJECTORIES = ("final", "mean", "max")

@dataclasses.dataclass(frozen=True)
class Config:
    """Developmental settings; defaults are the paper's where it gives them.

    Dynamic fields (`DYNAMIC`) are traced arguments of the compiled generation.
    """

    DYNAMIC: ClassVar[tuple[str, ...]] = ("diversity_tolerance", "diversity_factor")

    population: int = 20
    generations: int = 500
    elitism: float = 0.5
    crossover_fraction: float = 0.4
    num_labels: int = 7
    iterations: int = 20
    iteration_schedule: str = "fixed"
    iterations_start: int = 5
    max_tets: int = 4096
    steps: int = 4000
    cycle_period: int = 200
    cycle_low: float = 0.8
    fitness_filter: str = "median"
    fitness_window: int = 5
    trajectory: str = "final"
    trajectory_stages: int = 5
    diversity: bool = True
    diversity_tolerance: float = 0.1
    diversity_factor: float = 3.0
    sim: physics.SimConfig = SIM

    def __post_init__(self):
        schemes.check_positive_int("population", self.population, 2)
        schemes.check_positive_int("generations", self.generations)
        schemes.check_positive_int("iterations", self.iterations)
        schemes.check_positive_int("max_tets", self.max_tets)
        schemes.check_positive_int("steps", self.steps)
        schemes.check_positive_int("cycle_period", self.cycle_period)
        schemes.check_positive_int("trajectory_stages", self.trajectory_stages)
        schemes.check_positive_int("num_labels", self.num_labels, 4)
        schemes.check_range("elitism", self.elitism, 0.0, 1.0)
        schemes.check_range("crossover_fraction", self.crossover_fraction, 0.0, 1.0)
        schemes.check_range("cycle_low", self.cycle_low, 0.0, 1.0)
        schemes.check_range("diversity_tolerance", self.diversity_tolerance, 0.0, np.inf)
        schemes.check_range("diversity_factor", self.diversity_factor, 0.0, np.inf)
        schemes.check_choice("iteration_schedule", self.iteration_schedule,
                             ITERATION_SCHEDULES)
        schemes.check_choice("trajectory", self.trajectory, TRAJECTORIES)
        schemes.check_choice("fitness_filter", self.fitness_filter, fitnesslib.FILTERS)
        if self.iteration_schedule == "linear":
            schemes.check_positive_int("iterations_start", self.iterations_start)
            if self.iterations_start > self.iterations:
                raise ValueError(f"iterations_start={self.iterations_start} exceeds "
                                 f"iterations={self.iterations}")
        if self.num_elites >= self.population:
            raise ValueError(f"elitism={self.elitism} leaves no offspring in a population "
                             f"of {self.population}")
        if self.sim.solver == "gauss_seidel":
            raise ValueError("sim.solver='gauss_seidel' cannot simulate grown bodies: their "
                             "colourings (made in jit) can miss rows; use 'auto' or 'hybrid' "
                             "(Gauss-Seidel with a Jacobi pass for the missed rows)")
        window = self.fitness_window
        if not isinstance(window, int) or window < 1 or window % 2 == 0:
            raise ValueError(f"fitness_window must be a positive odd int, got {window!r}")
        cycles = self.steps // self.cycle_period
        needed = (window + 1) // 2 if self.fitness_filter == "median" else 1
        if cycles < needed:
            raise ValueError(
                f"steps={self.steps} hold {cycles} cycles of {self.cycle_period} steps; the "
                f"{self.fitness_filter} filter needs at least {needed}")

    @property
    def num_elites(self) -> int:
        return int(round(self.elitism * self.population))

    @property
    def num_crossover(self) -> int:
        """Offspring made by crossover; the others by mutation."""
        return int(round(self.crossover_fraction * (self.population - self.num_elites)))

    @property
    def capacity(self) -> lsystem.Capacity:
        return lsystem.Capacity(max_tets=self.max_tets, max_iterations=self.iterations)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class State:
    """Everything a run needs to continue exactly (P = population, K = labels).

    Attributes:
        key: `u32[2]` key data.
        generation: `i32[]` generations done.
        evaluations: `i32[]` rollouts done.
        grammar: the GA (`strategy.GAState`): `population` `i32[P, K, 5]`, the genomes to
            evaluate next; `fitness` `f32[P]`, the raw fitness of the last evaluation (-inf
            before the first); `best` `i32[K, 5]` and `best_fitness` of it.
        scores: `f32[P]` the last fitness after the diversity rule (what selection used).
    """

    key: jax.Array
    generation: jax.Array
    evaluations: jax.Array
    grammar: strategy.GAState
    scores: jax.Array


def num_generations(config: Config) -> int:
    return config.generations


def iterations_at(generation, config: Config):
    """Growth iterations at `generation` (traceable)."""
    if config.iteration_schedule == "fixed":
        return jnp.int32(config.iterations)
    return schedules.iterations_at(generation, config.iterations_start, config.iterations,
                                   config.generations)


def init(key, config: Config) -> State:
    """A fresh run: `population` uniformly random grammars."""
    key_genomes, key_run = jax.random.split(jax.random.wrap_key_data(schemes.key_data(key)))
    genomes = jax.vmap(lambda k: lsystem.random_genome(k, config.num_labels))(
        jax.random.split(key_genomes, config.population))
    return State(
        key=jax.random.key_data(key_run),
        generation=jnp.int32(0),
        evaluations=jnp.int32(0),
        grammar=strategy.init_state(genomes),
        scores=jnp.full(config.population, -jnp.inf, jnp.float32),
    )


def ga(config: Config) -> strategy.GA:
    """The paper's GA (section 5.3): 50 % elites and fitness-proportional parents, both on
    the diversity-adjusted scores; of the offspring, `num_crossover` single-point crossovers
    and the rest single mutations (`lsystem.crossover`, `lsystem.mutate`)."""
    return strategy.GA(num_elites=config.num_elites, selection="roulette",
                       crossover=lsystem.crossover,
                       mutate=lambda k, genome, params: lsystem.mutate(k, genome),
                       num_crossover=config.num_crossover)


# The developmental GA's offspring are fixed counts (`num_crossover`), not traced rates
# (plain floats: importing the module starts no JAX backend).
_NO_RATES = strategy.GAParams(crossover_rate=0.0, mutation_rate=0.0, mutation_scale=0.0)


def pairwise_edit_distance(genomes):
    """`i32[P, P]` edit distances between all genomes."""
    row = jax.vmap(lsystem.edit_distance, in_axes=(None, 0))
    return jax.vmap(row, in_axes=(0, None))(genomes, genomes)


def diversity_scores(fitness, distance, tolerance=0.1, factor=3.0):
    """Apply the diversity rule (module docstring) to raw fitness.

    Args:
        fitness: `f32[P]` raw fitness (-inf for failed).
        distance: `[P, P]` edit distances.
        tolerance: relative fitness closeness (0.1).
        factor: edit distance per rank of gap below which the lower-ranked is a duplicate.

    Returns:
        `f32[P]`: the fitness, with each duplicate's set to 0.
    """
    f = ops.sanitize_fitness(fitness)
    ok = jnp.isfinite(f)
    rank = jnp.argsort(ops.rank_order(f))  # 0 = best
    higher = rank[:, None] < rank[None, :]  # [i, j]: i outranks j
    gap = (rank[None, :] - rank[:, None]).astype(jnp.float32)
    both = ok[:, None] & ok[None, :]
    fi, fj = f[:, None], f[None, :]
    safe_i, safe_j = jnp.where(both, fi, 0.0), jnp.where(both, fj, 0.0)
    equal = safe_i == safe_j
    close = jnp.abs(safe_i - safe_j) <= tolerance * jnp.minimum(jnp.abs(safe_i), jnp.abs(safe_j))
    near = distance.astype(jnp.float32) < factor * gap
    duplicate = jnp.any(higher & both & (equal | (close & near)), axis=0)
    return jnp.where(duplicate, 0.0, f)


def stage_iterations(iterations, stages: int):
    """Iterations of the `stages` trajectory stages: `ceil(j * n / S)`, `j = 1 .. S`, at
    least 1; the last is `n` itself (traceable in `iterations`)."""
    j = jnp.arange(1, stages + 1, dtype=jnp.int32)
    return jnp.maximum((j * iterations + stages - 1) // stages, 1).astype(jnp.int32)


# The tet colour table of a grown body holds `GROWN_TET_SLACK * max_tets` slots (the solver's
# cost per pass follows the table, padding included), less than a jit colouring's default
# (`colouring.TET_SLACK`, 1.8, sized for voxel meshes): random genomes grown into 64 to 512
# tets colour completely from 1.3 on, and the few that miss rows in larger capacities have
# vertices in more tets than any width fixes (their missed rows take the hybrid's Jacobi
# pass; docs/physics.md, "Every body runs Gauss-Seidel").
GROWN_TET_SLACK = 1.4


def colour_grown(mesh):
    """One grown body (no batch axis) with the tet colouring its rollouts use (jittable):
    `colouring.with_colouring` at `GROWN_TET_SLACK`."""
    width = colouring.default_width(mesh.tets.shape[0], colouring.NUM_COLOURS, GROWN_TET_SLACK)
    return colouring.with_colouring(mesh, colouring.NUM_COLOURS, tet_width=width,
                                    colour_edges=False)[0]


def body_sim(config: Config) -> physics.SimConfig:
    """The simulator settings grown bodies are rolled out with: `config.sim`, its solver
    "auto" resolved to "hybrid" (Gauss-Seidel over `colour_grown`'s table, with averaged
    Jacobi only for tets the colouring missed)."""
    return physics.model.resolved_config(config.sim, False)


def simulate_grown(meshes, config: Config, num_steps: int | None = None,
                   record_every: int | None = None) -> physics.Rollout:
    """Roll out a stacked batch of grown bodies under the stiffness cycle, as the scheme's
    evaluation does: each body coloured in `jit` (`colour_grown`), then
    `physics.simulate_bodies` (one disjoint mesh).
    Returns a `physics.Rollout` with a leading batch axis."""
    return physics.simulate_bodies(jax.vmap(colour_grown)(meshes), physics.Material.best_guess(),
                                   config.steps if num_steps is None else num_steps,
                                   stiffness_cycle=stiffness_cycle(config), config=body_sim(config),
                                   record_every=record_every)


def _evaluate(genomes, iterations, cfg: Config):
    """Grow and roll out every genome (at every trajectory stage): `(fitness f32[P], info)`."""
    capacity = cfg.capacity
    stages = 1 if cfg.trajectory == "final" else cfg.trajectory_stages
    p = genomes.shape[0]
    flat_genomes = jnp.repeat(genomes, stages, axis=0)
    flat_iterations = jnp.tile(stage_iterations(iterations, stages), p)
    def grow_and_roll_out(genomes, iterations):
        grown = jax.vmap(lambda g, n: lsystem.grow(g, n, capacity))(genomes, iterations)
        r = simulate_grown(grown.mesh, cfg)
        return grown, jax.vmap(score(cfg))(r.centroid, r.failed)

    # With several devices the genomes are split over them (softjax.sharding).
    grown, raw = sharding.map_population(grow_and_roll_out, flat_genomes, flat_iterations)
    per_stage = ops.sanitize_fitness(raw).reshape(p, stages)
    if cfg.trajectory == "max":
        fitness = jnp.max(per_stage, axis=1)
    else:
        # "final" has one stage; "mean" averages them (a failed stage fails the genome).
        fitness = jnp.mean(per_stage, axis=1)
    final = jax.tree.map(lambda x: x.reshape((p, stages) + x.shape[1:])[:, -1], grown)
    info = {
        "num_tets": jnp.sum(final.mesh.tet_mask, axis=-1).astype(jnp.int32),
        "overflowed": jnp.sum(final.overflowed).astype(jnp.int32),
        "stage_fitness": per_stage,
    }
    return fitness, info


def _generation(state: State, params: dict, cfg: Config):
    g = state.generation
    iterations = iterations_at(g, cfg)
    strategy_ = ga(cfg)
    key, key_breed = jax.random.split(jax.random.wrap_key_data(state.key))
    genomes, _ = strategy_.ask(key_breed, state.grammar, _NO_RATES)
    fitness, info = _evaluate(genomes, iterations, cfg)
    distance = pairwise_edit_distance(genomes)
    if cfg.diversity:
        scores = diversity_scores(fitness, distance, params["diversity_tolerance"],
                                  params["diversity_factor"])
    else:
        scores = fitness
    grammar = strategy_.tell(key_breed, genomes, fitness, state.grammar, _NO_RATES,
                             scores=scores)

    p = cfg.population
    evaluations = state.evaluations + evaluations_per_generation(cfg)
    new_state = State(
        key=jax.random.key_data(key),
        generation=g + 1,
        evaluations=evaluations,
        grammar=grammar,
        scores=scores,
    )
    off_diagonal = jnp.sum(distance) / max(p * (p - 1), 1)
    metrics = {
        "generation": g,
        "iterations": iterations,
        "fitness": grammar.fitness,
        "scores": scores,
        **schemes.population_stats(grammar.fitness, ""),
        "best_genome": grammar.best,
        "diversity": off_diagonal.astype(jnp.float32),
        "num_zeroed": jnp.sum((scores == 0) & (fitness != 0)).astype(jnp.int32),
        "num_tets": info["num_tets"],
        "overflowed": info["overflowed"],
        "stage_fitness": info["stage_fitness"],
        "evaluations": evaluations,
    }
    return new_state, metrics


_compiled = compiler.jit(_generation, static_argnames=("cfg",))


def make_generation(config: Config):
    """The compiled `generation(state) -> (state, metrics)` for `config`.

    Metrics: `generation`, `iterations` used, `fitness` `f32[P]` (raw) and `scores` (after
    the diversity rule), `best`/`mean`/`median`/`failed` of the raw fitness, `best_genome`,
    `diversity` (mean pairwise edit distance), `num_zeroed` (genomes the diversity rule
    zeroed), `num_tets` `i32[P]` of the grown bodies, `overflowed` (how many), and
    `stage_fitness` `f32[P, S]` along the trajectory, `evaluations` so far.
    """
    static, params = schemes.static_part(config), schemes.dynamic_part(config)
    return lambda state: _compiled(sharding.replicate(state), params, cfg=static)


def run_generation(state: State, config: Config):
    """One generation with `wall_seconds` (host time of the compiled call) in the metrics."""
    return schemes.timed(make_generation(config), state)


def phenotype(genome, config: Config, generation: int | None = None):
    """The grown body (`lsystem.Grown`) of `genome` at the iterations of `generation`
    (default: the end count), e.g. to export the best robot with `mesh.save_stl`."""
    n = config.iterations if generation is None else int(iterations_at(generation, config))
    return lsystem.grow(jnp.asarray(genome, jnp.int32), n, config.capacity)


def best(state: State, config: Config) -> dict:
    """The best genome of the last evaluation, printable and exportable (host)."""
    genome = np.asarray(state.grammar.best)
    last = max(int(state.generation) - 1, 0)
    return {
        "scheme": "developmental",
        "generation": int(state.generation),
        "fitness": float(state.grammar.best_fitness),
        "iterations": int(iterations_at(last, config)),
        "genome": genome.tolist(),
        "rules": lsystem.to_text(genome),
    }


def stiffness_cycle(config: Config) -> physics.StiffnessCycle:
    """The stiffness cycle grown bodies move by."""
    return physics.StiffnessCycle(period=float(config.cycle_period), low=config.cycle_low)


def score(config: Config):
    """The scheme's fitness of one rollout, `score(centroid, failed=None)`."""
    def one(centroid, failed=None):
        return fitnesslib.cycle_distance(centroid, config.cycle_period, config.fitness_filter,
                                         config.fitness_window, failed=failed)

    return one


def robot(best: dict, config: Config) -> schemes.Robot:
    """A `best(state, config)` dict as the robot its fitness was scored as: the genome grown
    for the iterations of its generation, coloured as in the evaluation (`colour_grown`)."""
    last = max(int(best["generation"]) - 1, 0)
    grown = phenotype(np.asarray(best["genome"], np.int32), config, last)
    return schemes.Robot(colour_grown(grown.mesh), physics.Material.best_guess(), None,
                         stiffness_cycle(config), body_sim(config), config.steps, score(config))


def evaluations_per_generation(config: Config) -> int:
    """Every genome at each trajectory stage."""
    return config.population * (1 if config.trajectory == "final" else config.trajectory_stages)


def record(metrics: dict, config: Config) -> dict:
    """The grown bodies' sizes, for the generation's record."""
    tets = np.asarray(metrics["num_tets"])
    return {"num_tets_max": int(tets.max()), "num_tets_mean": float(tets.mean())}


SCHEME = schemes.Scheme(
    name="developmental", Config=Config, init=init, make_generation=make_generation,
    run_generation=run_generation, best=best, num_generations=num_generations, robot=robot,
    evaluations_per_generation=evaluations_per_generation, record=record,
    populations=("",),
    # not with iteration_schedule="linear": the schedule spans the run (experiments.config)
    run_length_fields=("generations",), mesh_fields={},
    plots=schemes.Plots(switch_column="iterations", switch_label="iterations change",
                        twin_column="iterations", twin_label="growth iterations"))
