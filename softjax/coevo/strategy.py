"""The schemes' genetic algorithm in evosax's shape: `init`, `ask`, `tell` over an explicit
state (`GAState`, arrays only) and params (`GAParams`, traced), with the static settings on
the strategy (`GA`, hashable).

A scheme's generation is then `ask` each population, evaluate what it asked, `tell` each
population its fitness:

    population, state = ga.ask(key, state, params)
    fitness = evaluate(population)
    state = ga.tell(key, population, fitness, state, params)

A GA breeds when it is told (the next population is part of its state, so a checkpoint
taken between generations holds exactly what the next one evaluates); `ask` draws nothing.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from softjax.coevo import operators as ops

SELECTIONS = ("tournament", "roulette")


class GAParams(NamedTuple):
    """The GA's traced settings: runs that differ only in them share one compilation.

    Attributes:
        crossover_rate: probability that an offspring is a crossover (`GA.num_crossover`
            None).
        mutation_rate: per-locus mutation probability (passed to `GA.mutate`).
        mutation_scale: mutation step as a fraction of each locus' range (ditto).
    """

    crossover_rate: jax.Array
    mutation_rate: jax.Array
    mutation_scale: jax.Array

    @classmethod
    def create(cls, crossover_rate=0.5, mutation_rate=0.1, mutation_scale=0.1) -> GAParams:
        return cls(*(jnp.float32(x) for x in (crossover_rate, mutation_rate, mutation_scale)))


class GAState(NamedTuple):
    """One population's state between generations (P genomes of any shape `G`).

    Attributes:
        population: `[P, *G]`, the genomes `ask` hands out next.
        fitness: `f32[P]` of the population last told (-inf before the first).
        best: `[*G]`, the best genome of the population last told (the initial one before).
        best_fitness: `f32[]`, its fitness.
    """

    population: jax.Array
    fitness: jax.Array
    best: jax.Array
    best_fitness: jax.Array


def init_state(population, best=None) -> GAState:
    """The state before any evaluation: `population` to be asked, fitness -inf, and `best`
    (default the first genome) as the best so far."""
    population = jnp.asarray(population)
    best = population[0] if best is None else jnp.asarray(best, population.dtype)
    return GAState(population=population,
                   fitness=jnp.full(population.shape[0], -jnp.inf, jnp.float32),
                   best=best, best_fitness=jnp.float32(-jnp.inf))


@dataclasses.dataclass(frozen=True)
class GA:
    """A generational GA with elitism (static settings; jit static arguments).

    Attributes:
        num_elites: genomes carried over unchanged, best first.
        mutate: `mutate(key, genome, params) -> genome`.
        crossover: `crossover(key, a, b) -> child`.
        selection: "tournament" or "roulette" (fitness-proportional) parents.
        tournament_size: with "tournament".
        num_crossover: None: each offspring is a crossover with probability
            `params.crossover_rate`, then mutated (the gait schemes); an int: exactly that
            many offspring are crossovers and the rest mutants, nothing both (the
            developmental scheme, section 5.3 of the paper).
    """

    num_elites: int
    mutate: Callable
    crossover: Callable
    selection: str = "tournament"
    tournament_size: int = 3
    num_crossover: int | None = None

    def __post_init__(self):
        if self.selection not in SELECTIONS:
            raise ValueError(f"selection must be one of {SELECTIONS}, got {self.selection!r}")
        if not isinstance(self.num_elites, int) or self.num_elites < 0:
            raise ValueError(f"num_elites must be an int >= 0, got {self.num_elites!r}")

    def init(self, population, best=None) -> GAState:
        """`init_state(population, best)`: the GA's state needs none of its settings."""
        return init_state(population, best)

    def ask(self, key, state: GAState, params: GAParams) -> tuple[jax.Array, GAState]:
        """The genomes to evaluate next (bred by the last `tell`)."""
        del key, params  # the GA breeds in tell
        return state.population, state

    def tell(self, key, population, fitness, state: GAState, params: GAParams,
             scores=None) -> GAState:
        """Record `fitness` `f32[P]` of the asked `population` and breed the next one.

        Args:
            key: PRNG key of the breeding.
            population, fitness: what was asked and its fitness (failed: -inf or NaN).
            state: the state it was asked from.
            params: `GAParams`.
            scores: optional `f32[P]` used for elitism and parent selection instead of the
                fitness (e.g. after a diversity rule); the best is always by fitness.
        """
        del state  # everything the GA keeps is recomputed from the told population
        fitness = ops.sanitize_fitness(fitness)
        order = ops.rank_order(fitness)
        best = jax.tree.map(lambda x: x[order[0]], population)
        selection_fitness = fitness if scores is None else scores
        next_population = self._breed(key, population, selection_fitness, params)
        return GAState(population=next_population, fitness=fitness, best=best,
                       best_fitness=fitness[order[0]])

    def _breed(self, key, population, fitness, params):
        mutate = lambda k, g: self.mutate(k, g, params)
        if self.num_crossover is None:
            return ops.breed(key, population, fitness, num_elites=self.num_elites,
                             mutate=mutate,
                             crossover=lambda k, a, b: (self.crossover(k, a, b), None),
                             crossover_rate=params.crossover_rate, selection=self.selection,
                             tournament_size=self.tournament_size)
        num_offspring = population.shape[0] - self.num_elites
        num_cross, num_mutate = self.num_crossover, num_offspring - self.num_crossover
        if num_mutate < 0:
            raise ValueError(f"num_crossover={num_cross} exceeds the {num_offspring} offspring")
        key_parents, key_cross, key_mutate = jax.random.split(key, 3)
        parents = ops.select(key_parents, fitness, 2 * num_cross + num_mutate, self.selection,
                             self.tournament_size)
        first = population[parents[:num_cross]]
        second = population[parents[num_cross:2 * num_cross]]
        crossed = jax.vmap(self.crossover)(jax.random.split(key_cross, num_cross), first,
                                           second)
        mutated = jax.vmap(mutate)(jax.random.split(key_mutate, num_mutate),
                                   population[parents[2 * num_cross:]])
        offspring = jnp.concatenate([crossed, mutated], axis=0)
        return ops.with_elites(population, fitness, offspring, self.num_elites)


__all__ = ["GA", "GAParams", "GAState", "SELECTIONS", "init_state"]
