"""The GA strategy (`softjax.coevo.strategy`): ask/tell bookkeeping, elitism, the fixed
crossover/mutation split, and that it optimises a function whose optimum is known."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from softjax.coevo import operators as ops
from softjax.coevo import strategy

LOWER, UPPER = jnp.full(5, -1.0), jnp.full(5, 1.0)
TARGET = jnp.array([0.3, -0.5, 0.1, 0.7, -0.2])


def _ga(**kw):
    return strategy.GA(
        num_elites=kw.pop("num_elites", 2),
        crossover=lambda k, a, b: ops.two_point_crossover(k, a, b)[0],
        mutate=lambda k, x, p: ops.gaussian_mutation(k, x, LOWER, UPPER, p.mutation_rate,
                                                     p.mutation_scale, "reflect"), **kw)


def _sphere(x):
    return -jnp.sum((x - TARGET) ** 2, axis=-1)


@jax.jit
def _run(key):
    ga, params = _ga(), strategy.GAParams.create(0.5, 0.3, 0.1)
    key, init_key = jax.random.split(key)
    state = ga.init(jax.random.uniform(init_key, (24, 5), minval=-1.0, maxval=1.0))

    def generation(state, key):
        population, state = ga.ask(key, state, params)
        state = ga.tell(key, population, _sphere(population), state, params)
        return state, state.best_fitness

    return jax.lax.scan(generation, state, jax.random.split(key, 40))


def test_tell_records_the_best_and_keeps_the_elites():
    ga, params = _ga(num_elites=3), strategy.GAParams.create()
    population = jax.random.uniform(jax.random.key(0), (10, 5), minval=-1.0, maxval=1.0)
    state = ga.init(population)
    assert np.all(np.isneginf(state.fitness)) and np.isneginf(state.best_fitness)
    asked, same = ga.ask(jax.random.key(1), state, params)
    np.testing.assert_array_equal(asked, population)
    assert same is state
    fitness = _sphere(asked).at[4].set(jnp.nan)  # a failed rollout
    told = ga.tell(jax.random.key(2), asked, fitness, state, params)
    finite = np.where(np.isfinite(fitness), fitness, -np.inf)
    assert int(np.argmax(finite)) != 4
    np.testing.assert_array_equal(told.best, asked[int(np.argmax(finite))])
    assert float(told.best_fitness) == pytest.approx(float(finite.max()))
    assert np.isneginf(told.fitness[4])  # failed is -inf, never NaN
    order = np.argsort(-finite, kind="stable")[:3]
    np.testing.assert_array_equal(told.population[:3], asked[order])
    assert np.all((told.population >= LOWER) & (told.population <= UPPER))


def test_fixed_split_breeds_exactly_the_crossovers_and_mutants_asked_for():
    ga = strategy.GA(num_elites=2, num_crossover=3, selection="roulette",
                     crossover=lambda k, a, b: jnp.full_like(a, 100.0),
                     mutate=lambda k, x, p: jnp.full_like(x, -100.0))
    population = jnp.arange(10.0)[:, None] * jnp.ones((10, 2))
    told = ga.tell(jax.random.key(0), population, jnp.arange(10.0), ga.init(population),
                   strategy.GAParams.create())
    rows = np.asarray(told.population)[:, 0]
    np.testing.assert_array_equal(rows[:2], [9.0, 8.0])  # elites, best first
    assert (rows == 100.0).sum() == 3 and (rows == -100.0).sum() == 5
    with pytest.raises(ValueError, match="num_crossover=9 exceeds the 8 offspring"):
        strategy.GA(num_elites=2, num_crossover=9, crossover=None, mutate=None).tell(
            jax.random.key(0), population, jnp.arange(10.0), ga.init(population),
            strategy.GAParams.create())
    with pytest.raises(ValueError, match="selection must be one of"):
        strategy.GA(num_elites=1, crossover=None, mutate=None, selection="best")


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_ga_climbs_a_sphere_towards_its_optimum(seed):
    state, best = _run(jax.random.key(seed))
    best = np.asarray(best)
    # elitism: the best never gets worse; and 40 generations get near the optimum (0), from
    # a start whose best is typically -0.3
    assert np.all(np.diff(best) >= 0)
    assert best[-1] > -0.02 and best[-1] > best[0]
    np.testing.assert_allclose(state.best, TARGET, atol=0.15)
