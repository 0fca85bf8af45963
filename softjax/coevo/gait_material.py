"""Gait-Material: co-evolve material properties and gaits on a fixed body and fixed muscles.

Rieffel et al. 2014, section 4: the caterpillar with 8 fixed muscles (4 per side,
`mesh.gait_material_muscles`); a population of gaits (8 x (period, phase, duty)) and one of
materials (the 4 values of `physics.MATERIAL_BOUNDS`), 40 each. Gaits are evaluated with a
reference material, materials with a reference gait, initially fixed best guesses; every
10th generation each population takes the other's current best as its new reference.
Both populations are evaluated every generation, together in one batch of 2 x 40 rollouts.

Mesh-resolution scaling (section 4.2, `schedules.ResolutionSchedule`): with 0 switches
the run stays on `end_resolution`; otherwise it starts on "low" and switches every
`resolution_every` (30) generations through evenly picked intermediate meshes to the end
mesh. At a switch (done on the host, in `run_generation`) the muscles move to the new mesh
by position (`mesh.muscles_to_mesh`) and both populations, their fitness and the
references carry over unchanged. The generation is compiled once per resolution (jax caches
it by the mesh's shapes), so a run recompiles only at its switches.

Choices the paper leaves open: as in `gait_muscle` (gait bounds, GA settings); the best-
guess material is `physics.Material.best_guess()`, the best-guess gait
`gait.peristaltic`; the material genome is mutated with the same per-locus rate and
relative scale as the gaits and crossed over at two points of its 4 loci; 150 generations
by default, enough for 4 switches every 30 generations to spend 30 on each mesh.

Hybrid option (`refine="gradient"`, not in the paper): every `refine_every` generations the
`refine_elites` best gaits and materials take `refine_steps` steps of gradient ascent
(`softjax.gradient.refine_elites`, Adam in logit space) on the GA's own fitness, each
against the reference it will be evaluated with next generation, and go back into the
population in place of its last offspring, beside the unchanged elites. Gradients need the
sigmoid-smoothed square wave, so the refinement simulates with `smooth_wave=True` whatever
`sim` says; the GA's next evaluation judges the refined copies under its own `sim`, which is
why they are added rather than substituted: an elite is never lost to a step that helped
only the smoothed objective. The refinement is a separate compiled call on the host between
generations (compiled once per mesh); it draws no random numbers, so a run with it is as
reproducible and resumable as one without.

Swap option (`swap_rule`, not in the paper): "paper" exchanges both references at every
swap, as above; "best_pair" keeps the best robot found as the pair of references. At a swap
the two populations' bests are compared: when the best material (scored with the reference
gait) went further than the best gait (scored with the reference material), the reference
gait stays and the material reference becomes that best material, and the other way round.
So the references always make up the furthest robot either population has scored, and a
better best-guess gait is not thrown away for a worse evolved one (RESULTS.md, "Gait-Material
at the paper's scale", shows the paper's rule doing that on two seeds of two).

Body option (`shape`): the caterpillar, as in the paper's section 4, or the lozenge of its
Fig. 1 (`mesh.lozenge`, 20 x 10 x 4 cm), with the same 8 muscles placed by the same relative
anchors (on the lozenge they run along its slanted flanks, front to back).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from softjax import compiler, gradient, physics, sharding
from softjax import gait as gaitlib
from softjax import mesh as meshlib
from softjax.coevo import fitness as fitnesslib
from softjax.coevo import operators as ops
from softjax.coevo import schedules, schemes, strategy

__all__ = ["Config", "FITNESSES", "MATERIAL_LOWER", "MATERIAL_UPPER", "NUM_MUSCLES", "REFINES",
           "REFINE_CHECKPOINT", "REFINE_FIELDS", "SCHEME", "SHAPES", "SIM", "SWAP_RULES", "State",
           "UNCOMPILED_FIELDS", "best", "body", "evaluations_per_generation", "init",
           "make_generation", "num_generations", "record", "references", "refine_due", "robot",
           "run_generation", "strategies", "switch_resolution"]

NUM_MUSCLES = 8
FITNESSES = ("distance", "forward_distance", "steady")
REFINES = ("none", "gradient")
SWAP_RULES = ("paper", "best_pair")
"""`Config.swap_rule`: both references exchanged at a swap, or the best pair kept."""
SHAPES = {"caterpillar": meshlib.caterpillar, "lozenge": meshlib.lozenge}
"""The fixed bodies (`Config.shape`): the caterpillar of section 4 and the lozenge of Fig. 1."""
# Fields read only by the refinement: the GA generation is compiled without them, so runs that
# differ only in these share it.
REFINE_FIELDS = ("refine", "refine_every", "refine_elites", "refine_steps", "refine_window")
# Fields that the compiled GA generation does not read as static values: the run length and
# the resolution schedule (host side; the mesh is an argument), the refinement's, and
# `swap_every` (passed traced). Runs that differ only in these share one compilation.
UNCOMPILED_FIELDS = ("generations", "end_resolution", "num_switches", "resolution_every",
                     "swap_every") + REFINE_FIELDS
MATERIAL_LOWER = np.array([lo for lo, _ in physics.MATERIAL_BOUNDS.values()], np.float32)
MATERIAL_UPPER = np.array([hi for _, hi in physics.MATERIAL_BOUNDS.values()], np.float32)

SIM = schemes.GAIT_SIM
"""The simulator settings of the gait schemes (`schemes.GAIT_SIM`)."""

@dataclasses.dataclass(frozen=True)
class Config:
    """Gait-Material settings; defaults are the paper's where it gives them; `sim` is `SIM`.

    Dynamic fields (`DYNAMIC`) are traced arguments of the compiled generation; changing
    them does not recompile.

    The `refine*` fields set the hybrid option (module docstring): `refine` "none" or
    "gradient"; every `refine_every` generations `refine_elites` elites of each population
    (at most `num_elites`, and at most the `population - num_elites` offspring rows they
    replace) take `refine_steps` Adam steps of `refine_learning_rate` (logit space);
    `refine_window` > 0 truncates the gradient to windows of that many steps
    (`gradient.refine_elites(window_mode="sum")`), 0 keeps it exact over the horizon.
    """

    DYNAMIC: ClassVar[tuple[str, ...]] = ("mutation_rate", "mutation_scale", "crossover_rate",
                                          "refine_learning_rate")

    population: int = 40
    generations: int = 150
    swap_every: int = 10
    steps: int = 8000
    end_resolution: str = "low"
    num_switches: int = 0
    resolution_every: int = 30
    period_min: float = gaitlib.PERIOD_MIN
    period_max: float = gaitlib.PERIOD_MAX
    duty_min: float = gaitlib.DUTY_MIN
    duty_max: float = gaitlib.DUTY_MAX
    mutation_rate: float = 0.1
    mutation_scale: float = 0.1
    boundary: str = "reflect"
    crossover_rate: float = 0.5
    num_elites: int = 2
    selection: str = "tournament"
    tournament_size: int = 3
    fitness: str = "distance"
    refine: str = "none"
    refine_every: int = 10
    refine_elites: int = 2
    refine_steps: int = 3
    refine_learning_rate: float = 0.1
    refine_window: int = 0
    shape: str = "caterpillar"
    swap_rule: str = "paper"
    sim: physics.SimConfig = SIM

    def __post_init__(self):
        schemes.check_gait_ga(self, FITNESSES)
        schemes.check_positive_int("generations", self.generations)
        schemes.check_positive_int("swap_every", self.swap_every)
        schemes.check_positive_int("resolution_every", self.resolution_every)
        schemes.check_choice("end_resolution", self.end_resolution, meshlib.RESOLUTIONS)
        schemes.check_choice("shape", self.shape, SHAPES)
        schemes.check_choice("swap_rule", self.swap_rule, SWAP_RULES)
        schemes.check_choice("refine", self.refine, REFINES)
        schemes.check_positive_int("refine_every", self.refine_every)
        schemes.check_positive_int("refine_steps", self.refine_steps)
        schemes.check_positive_int("refine_elites", self.refine_elites)
        if self.refine != "none" and not (
                self.refine_elites <= min(self.num_elites, self.population - self.num_elites)):
            raise ValueError(f"refine_elites={self.refine_elites} must be at most num_elites="
                             f"{self.num_elites} (the elites are refined) and at most "
                             f"population - num_elites = {self.population - self.num_elites} "
                             f"(the offspring rows the refined copies take)")
        if self.refine != "none" and self.fitness not in gradient.OBJECTIVES:
            raise ValueError(f"refine={self.refine!r} climbs the fitness by gradient, which "
                             f"exists for {gradient.OBJECTIVES}, not fitness={self.fitness!r}")
        schemes.check_range("refine_learning_rate", self.refine_learning_rate, 0.0, np.inf)
        if not self.refine_learning_rate > 0:
            raise ValueError(f"refine_learning_rate must be > 0, got "
                             f"{self.refine_learning_rate!r}")
        if not (isinstance(self.refine_window, int) and not isinstance(self.refine_window, bool)
                and 0 <= self.refine_window <= self.steps):
            raise ValueError(f"refine_window must be an int in [0, steps={self.steps}] (0: "
                             f"exact gradient), got {self.refine_window!r}")
        self.schedule  # noqa: B018 -- validates end_resolution with num_switches

    @property
    def schedule(self) -> schedules.ResolutionSchedule:
        return schedules.ResolutionSchedule.create(self.end_resolution, self.num_switches,
                                                   self.resolution_every)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class State:
    """Everything a run needs to continue exactly (P = population, M = 8 muscles).

    Attributes:
        key: `u32[2]` key data.
        generation: `i32[]` generations done.
        evaluations: `i32[]` rollouts done.
        stage: `i32[]` index into `config.schedule.stages` of the current mesh.
        pairs: `i32[M, 2]` the fixed muscles on the current mesh.
        gait: the gaits' GA (`strategy.GAState`): `population` `f32[P, M, 3]` to evaluate
            next, the fitness and best of its last evaluation.
        material: the materials' GA: `population` `f32[P, 4]`.
        ref_gait, ref_material: the references each population is evaluated with.
    """

    key: jax.Array
    generation: jax.Array
    evaluations: jax.Array
    stage: jax.Array
    pairs: jax.Array
    gait: strategy.GAState
    material: strategy.GAState
    ref_gait: jax.Array
    ref_material: jax.Array


@functools.lru_cache(maxsize=8)
def body(resolution: str, shape: str = "caterpillar") -> meshlib.TetMesh:
    """The body `shape` (`SHAPES`: the caterpillar or the paper's lozenge) at `resolution`,
    placed on the ground (cached)."""
    schemes.check_choice("shape", shape, SHAPES)
    return meshlib.place_on_ground(SHAPES[shape](resolution))


def _bounds(cfg: Config):
    return gaitlib.bounds(NUM_MUSCLES, cfg.period_min, cfg.period_max, cfg.duty_min,
                          cfg.duty_max)


def num_generations(config: Config) -> int:
    return config.generations


def init(key, config: Config) -> State:
    """A fresh run: random gaits and materials, best-guess references, first mesh."""
    mesh = body(config.schedule.stages[0], config.shape)
    pairs = jnp.asarray(meshlib.gait_material_muscles(mesh), jnp.int32)
    key_gait, key_material, key_run = jax.random.split(
        jax.random.wrap_key_data(schemes.key_data(key)), 3)
    lower, upper = _bounds(config)
    gaits = gaitlib.uniform(key_gait, config.population, lower, upper)
    materials = gaitlib.uniform(key_material, config.population,
                                     jnp.asarray(MATERIAL_LOWER), jnp.asarray(MATERIAL_UPPER))
    ref_gait = gaitlib.peristaltic(mesh, pairs)
    ref_material = physics.Material.best_guess().as_array()
    return State(
        key=jax.random.key_data(key_run),
        generation=jnp.int32(0),
        evaluations=jnp.int32(0),
        stage=jnp.int32(0),
        pairs=pairs,
        gait=strategy.init_state(gaits, best=ref_gait),
        material=strategy.init_state(materials, best=ref_material),
        ref_gait=ref_gait,
        ref_material=ref_material,
    )


def strategies(cfg: Config, params: dict):
    """`(gait GA, material GA, GAParams)`: `schemes.real_ga` on both, one set of rates."""
    return (schemes.real_ga(cfg, *_bounds(cfg)),
            schemes.real_ga(cfg, jnp.asarray(MATERIAL_LOWER), jnp.asarray(MATERIAL_UPPER)),
            schemes.ga_params(params))


def references(state: State, swap_every, swap_rule: str = "paper"):
    """`(swapped, ref_gait, ref_material)`: whether generation `state.generation` is a swap
    (every `swap_every`-th, never the first) and the references it evaluates with. At a swap
    "paper" takes both populations' current bests; "best_pair" takes only the better of the
    two (the material's best when its fitness is at least the gait's best), keeping the other
    reference, so the pair is the furthest robot scored (module docstring)."""
    swapped = (state.generation > 0) & (state.generation % swap_every == 0)
    if swap_rule == "paper":
        take_gait = take_material = swapped
    elif swap_rule == "best_pair":
        material_won = state.material.best_fitness >= state.gait.best_fitness
        take_gait, take_material = swapped & ~material_won, swapped & material_won
    else:
        raise ValueError(f"swap_rule must be one of {SWAP_RULES}, got {swap_rule!r}")
    return (swapped, jnp.where(take_gait, state.gait.best, state.ref_gait),
            jnp.where(take_material, state.material.best, state.ref_material))


def _generation(state: State, mesh, params: dict, swap_every, cfg: Config):
    g = state.generation
    p = cfg.population
    # Every `swap_every` generations the references are exchanged (`references`).
    swapped, ref_gait, ref_material = references(state, swap_every, cfg.swap_rule)
    gait_ga, material_ga, ga_params = strategies(cfg, params)
    key, key_gait, key_material = jax.random.split(jax.random.wrap_key_data(state.key), 3)
    gaits, _ = gait_ga.ask(key_gait, state.gait, ga_params)
    materials, _ = material_ga.ask(key_material, state.material, ga_params)

    # One batch: P gaits with the reference material, then P materials with the reference gait.
    batch_gaits = jnp.concatenate([gaits, jnp.broadcast_to(ref_gait, gaits.shape)])
    batch_materials = jnp.concatenate([jnp.broadcast_to(ref_material, materials.shape),
                                       materials])
    pairs = jnp.broadcast_to(state.pairs, (2 * p,) + state.pairs.shape)
    centroid, failed = schemes.simulate_gaits(mesh, pairs, batch_gaits, batch_materials,
                                              cfg.steps, cfg.sim)
    fitness = ops.sanitize_fitness(jax.vmap(getattr(fitnesslib, cfg.fitness))(centroid, failed))
    gait_state = gait_ga.tell(key_gait, gaits, fitness[:p], state.gait, ga_params)
    material_state = material_ga.tell(key_material, materials, fitness[p:], state.material,
                                      ga_params)

    evaluations = state.evaluations + 2 * p
    new_state = dataclasses.replace(
        state,
        key=jax.random.key_data(key),
        generation=g + 1,
        evaluations=evaluations,
        gait=gait_state,
        material=material_state,
        ref_gait=ref_gait,
        ref_material=ref_material,
    )
    lower, upper = _bounds(cfg)
    metrics = {
        "generation": g,
        "swapped": swapped,
        "stage": state.stage,
        "num_tets": jnp.sum(mesh.tet_mask).astype(jnp.int32),
        **schemes.population_stats(fitness, ""),
        **schemes.population_stats(gait_state.fitness, "gait_"),
        **schemes.population_stats(material_state.fitness, "material_"),
        "gait_fitness": gait_state.fitness,
        "material_fitness": material_state.fitness,
        "best_gait": gait_state.best,
        "best_material": material_state.best,
        "ref_gait": ref_gait,
        "ref_material": ref_material,
        "gait_diversity": ops.mean_pairwise_distance(gaits, lower, upper),
        "material_diversity": ops.mean_pairwise_distance(
            materials, jnp.asarray(MATERIAL_LOWER), jnp.asarray(MATERIAL_UPPER)),
        "evaluations": evaluations,
    }
    return new_state, metrics


_compiled = compiler.jit(_generation, static_argnames=("cfg",))

# Rollout segment length of the refinement's jax.checkpoint (longer horizons only): memory
# O(steps / 100 + 100) states instead of O(steps).
REFINE_CHECKPOINT = 100


def refine_due(generation: int, config: Config) -> bool:
    """Whether the elites are refined after the generation that brings the count to
    `generation` (every `refine_every`-th; never before the first evaluation)."""
    return config.refine != "none" and generation > 0 and generation % config.refine_every == 0


def _refine(state: State, mesh, learning_rate, swap_every, cfg: Config):
    """Refine the elite rows of a state between generations (see the module docstring).

    The elites are rows `0..refine_elites-1` of the bred populations (best first). Each is
    refined against the reference that the next generation evaluates it with (references
    are exchanged at the start of every `swap_every`-th generation), gaits and materials in
    one batch of `2 * refine_elites` rollouts; the refined copies replace the last
    `refine_elites` rows of each population.
    """
    r, p = cfg.refine_elites, cfg.population
    _, ref_gait, ref_material = references(state, swap_every, cfg.swap_rule)
    gaits = jnp.concatenate([state.gait.population[:r],
                             jnp.broadcast_to(ref_gait, (r,) + ref_gait.shape)])
    materials = jnp.concatenate([jnp.broadcast_to(ref_material, (r, 4)),
                                 state.material.population[:r]])
    is_gait = jnp.arange(2 * r) < r
    lower, upper = _bounds(cfg)
    new_gaits, new_materials, history = gradient.refine_elites(
        gaits, materials, mesh, state.pairs, cfg.steps, steps=cfg.refine_steps,
        learning_rate=learning_rate,
        checkpoint_every=REFINE_CHECKPOINT if cfg.steps > REFINE_CHECKPOINT else None,
        window=cfg.refine_window or None, window_mode="sum",
        config=dataclasses.replace(cfg.sim, smooth_wave=True), train=gradient.TRAINABLE,
        train_mask={"gait": is_gait, "material": ~is_gait}, bounds=(lower, upper),
        objective=cfg.fitness)
    gait = state.gait._replace(population=state.gait.population.at[p - r:].set(new_gaits[:r]))
    material = state.material._replace(
        population=state.material.population.at[p - r:].set(new_materials[r:]))
    state = dataclasses.replace(state, gait=gait, material=material)
    metrics = {"refined": jnp.bool_(True), "refine_start": history["distance"][:, 0],
               "refine_best": history["best"],
               "refine_rollouts": jnp.int32(2 * r * (cfg.refine_steps + 1))}
    return state, metrics


_compiled_refine = compiler.jit(_refine, static_argnames=("cfg",))


def _no_refine_metrics(cfg: Config) -> dict:
    nan = jnp.full(2 * cfg.refine_elites, jnp.nan, jnp.float32)
    return {"refined": jnp.bool_(False), "refine_start": nan, "refine_best": nan,
            "refine_rollouts": jnp.int32(0)}


def _compile_key(config: Config, fields) -> Config:
    """The static fields of `config` with `fields` at their defaults: a compilation key."""
    defaults = {f.name: f.default for f in dataclasses.fields(Config) if f.name in fields}
    return dataclasses.replace(schemes.static_part(config), **defaults)


def switch_resolution(state: State, config: Config) -> State:
    """Bring `state` onto the mesh that the schedule prescribes for its generation (host).

    Returns `state` itself when no switch is due; otherwise the muscles are moved to the
    new mesh by position and everything else carries over.
    """
    schedule = config.schedule
    stage = schedule.stage_at(int(state.generation))
    old = int(state.stage)
    if stage == old:
        return state
    old_mesh = body(schedule.stages[old], config.shape)
    new_mesh = body(schedule.stages[stage], config.shape)
    pairs = meshlib.muscles_to_mesh(np.asarray(state.pairs), old_mesh, new_mesh)
    return dataclasses.replace(state, stage=jnp.int32(stage),
                               pairs=jnp.asarray(pairs, jnp.int32))


def make_generation(config: Config):
    """`generation(state) -> (state, metrics)`: the resolution switch due (host), then the
    generation compiled for that mesh.

    Metrics: `generation`, `swapped` (references exchanged at the start of this
    generation), `stage` (index into `config.schedule.stages`), `num_tets` of the mesh,
    `best`/`mean`/`median`/`failed` over both populations' rollouts and per population
    (`gait_*`, `material_*`), `gait_fitness`, `material_fitness` `f32[P]`, `best_gait`,
    `best_material`, `ref_gait`, `ref_material`, `gait_diversity` and
    `material_diversity` (mean pairwise distance scaled to the bounds), `evaluations` (the
    GA's rollouts). With `refine="gradient"` also `refined` (the elites were refined after
    this generation), `refine_start` and `refine_best` `f32[2 * refine_elites]` (the
    smoothed-wave fitness of each refined elite before and after, gaits first; NaN when not
    refined) and `refine_rollouts` (value-and-gradient rollouts spent).
    """
    params = schemes.dynamic_part(config)
    key = _compile_key(config, UNCOMPILED_FIELDS)
    # the refinement simulates with the smoothed wave whatever `sim` says, so it is keyed so
    refine_key = _compile_key(config, (set(UNCOMPILED_FIELDS) - set(REFINE_FIELDS))
                              | {"refine_every"})
    refine_key = dataclasses.replace(refine_key,
                                     sim=dataclasses.replace(config.sim, smooth_wave=True))
    swap_every = jnp.int32(config.swap_every)
    stages = config.schedule.stages

    def generation(state):
        state = switch_resolution(state, config)
        mesh = body(stages[int(state.stage)], config.shape)
        state, metrics = _compiled(sharding.replicate(state), mesh, params, swap_every,
                                   cfg=key)
        if config.refine == "none":
            return state, metrics
        if refine_due(int(state.generation), config):
            state, extra = _compiled_refine(state, mesh, params["refine_learning_rate"],
                                            swap_every, cfg=refine_key)
        else:
            extra = _no_refine_metrics(config)
        return state, {**metrics, **extra}

    return generation


def run_generation(state: State, config: Config):
    """One generation with `wall_seconds` (host time, switch included) in the metrics."""
    return schemes.timed(make_generation(config), state)


def _printable(state: State, config: Config, gait, material, fitness) -> dict:
    """A robot of `state`'s mesh and muscles, printable and exportable (host)."""
    return {
        "scheme": "gait_material",
        "generation": int(state.generation),
        "fitness": float(fitness),
        "resolution": config.schedule.stages[int(state.stage)],
        "shape": config.shape,
        "gait": gaitlib.to_table(gait),
        "material": dict(zip(physics.MATERIAL_BOUNDS, map(float, np.asarray(material)),
                             strict=True)),
        "muscles": np.asarray(state.pairs).tolist(),
    }


def best(state: State, config: Config) -> dict:
    """The best robot of the last evaluation, printable and exportable (host): the better of
    (best gait, reference material) and (reference gait, best material)."""
    if float(state.gait.best_fitness) >= float(state.material.best_fitness):
        return best_gait(state, config)
    return _printable(state, config, state.ref_gait, state.material.best,
                      state.material.best_fitness)


def best_gait(state: State, config: Config) -> dict:
    """The gait population's best of the last evaluation with the reference material it was
    scored with, in the form of `best` (host): the best evolved gait (`best` may instead
    return the reference gait on an evolved material)."""
    return _printable(state, config, state.gait.best, state.ref_material,
                      state.gait.best_fitness)


def robot(best: dict, config: Config) -> schemes.Robot:
    """A `best(state, config)` dict as the robot its fitness was scored as."""
    return schemes.Robot(body(best["resolution"], config.shape),
                         physics.Material(**best["material"]),
                         gaitlib.to_muscles(best["muscles"], gaitlib.from_table(best["gait"])),
                         None, config.sim, config.steps, getattr(fitnesslib, config.fitness))


def evaluations_per_generation(config: Config) -> int:
    """Both populations, each against the other's reference (the refinement not counted)."""
    return 2 * config.population


def record(metrics: dict, config: Config) -> dict:
    """The mesh of the generation and its best material, for its record."""
    row = {"resolution": config.schedule.stages[int(metrics["stage"])]}
    for field, value in zip(physics.MATERIAL_BOUNDS, np.asarray(metrics["best_material"]),
                            strict=True):
        row[f"best_material.{field}"] = float(value)
    return row


SCHEME = schemes.Scheme(
    name="gait_material", Config=Config, init=init, make_generation=make_generation,
    run_generation=run_generation, best=best, num_generations=num_generations, robot=robot,
    evaluations_per_generation=evaluations_per_generation, record=record,
    populations=("gait_", "material_"), run_length_fields=("generations",),
    mesh_fields={"resolution": "end_resolution", "switches": "num_switches",
                 "switch_every": "resolution_every"},
    plots=schemes.Plots(switch_column="stage", switch_label="resolution switch",
                        annotate_column="resolution", extra=("materials",)))
