"""GA operators: bounds, exact crossover segments, selection frequencies, elitism."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from softjax.coevo import operators as ops

DRAWS = 20_000


def _keys(n, seed=0):
    return jax.random.split(jax.random.key(seed), n)


def _chi_square_ok(counts, probs, alpha=1e-4):
    """True when observed counts are consistent with `probs` (cells with p > 0)."""
    counts, probs = np.asarray(counts, float), np.asarray(probs, float)
    live = probs > 0
    expected = probs[live] * counts.sum()
    statistic = np.sum((counts[live] - expected) ** 2 / expected)
    return statistic < stats.chi2.ppf(1 - alpha, live.sum() - 1), statistic


# ------------------------------------------------------------------ Gaussian mutation
LOWER = jnp.array([20.0, 0.0, 0.1])
UPPER = jnp.array([200.0, 200.0, 0.9])


@pytest.mark.parametrize("boundary", ["clip", "reflect"])
def test_gaussian_mutation_keeps_bounds(boundary):
    genome = jnp.broadcast_to(jnp.array([25.0, 190.0, 0.5]), (10, 3))
    mutate = jax.jit(jax.vmap(
        lambda k: ops.gaussian_mutation(k, genome, LOWER, UPPER, 1.0, 2.0, boundary)
    ))
    out = np.asarray(mutate(_keys(2000)))
    assert np.all(out >= np.asarray(LOWER)) and np.all(out <= np.asarray(UPPER))
    at_bound = np.mean((out == np.asarray(LOWER)) | (out == np.asarray(UPPER)))
    if boundary == "clip":
        # A step of 2 ranges leaves the range most of the time, and clipping lands on it.
        assert at_bound > 0.3
    else:
        # Reflection maps back inside: landing exactly on a bound has probability ~0.
        assert at_bound < 0.01


def test_gaussian_mutation_rate_and_scale():
    genome = jnp.full((10, 3), 0.5) * (LOWER + UPPER)
    rate, scale = 0.3, 0.01
    out = jax.jit(jax.vmap(lambda k: ops.gaussian_mutation(k, genome, LOWER, UPPER, rate, scale)))(
        _keys(2000)
    )
    changed = np.asarray(out != genome)
    n = changed.size
    assert abs(changed.mean() - rate) < 4 * np.sqrt(rate * (1 - rate) / n)
    # The step's spread is scale x range, per locus type (no clipping from mid-range).
    step = np.asarray((out - genome) / (UPPER - LOWER))[changed]
    assert abs(step.std() / scale - 1) < 0.05
    assert np.array_equal(np.asarray(ops.gaussian_mutation(_keys(1)[0], genome, LOWER, UPPER,
                                                           0.0, scale)), np.asarray(genome))


def test_gaussian_mutation_rejects_unknown_boundary():
    with pytest.raises(ValueError, match="boundary"):
        ops.gaussian_mutation(_keys(1)[0], jnp.zeros(3), 0.0, 1.0, 0.5, 0.1, "wrap")


# ------------------------------------------------------------------ integer mutation
def test_candidate_mutation_draws_only_real_candidates_uniformly():
    candidates = jnp.array([3, 7, 11, 19, -1, -1])  # two padding entries
    genome = jnp.full((10, 2), 3, dtype=jnp.int32)
    out = np.asarray(jax.jit(jax.vmap(
        lambda k: ops.candidate_mutation(k, genome, 1.0, candidates, 4)
    ))(_keys(DRAWS // 20)))
    assert set(np.unique(out)) <= {3, 7, 11, 19}
    counts = [np.sum(out == c) for c in (3, 7, 11, 19)]
    ok, statistic = _chi_square_ok(counts, [0.25] * 4)
    assert ok, statistic


def test_neighbour_table_and_mutation():
    # Path 0-1-2, a triangle 3-4-5 and an isolated vertex 6; edge 2-3 leaves the subset.
    edges = np.array([[0, 1], [1, 2], [2, 3], [3, 4], [4, 5], [3, 5]])
    subset = [0, 1, 2, 4, 5, 6]
    table, counts = ops.neighbour_table(edges, 7, vertices=subset)
    expected = {0: {1}, 1: {0, 2}, 2: {1}, 3: set(), 4: {5}, 5: {4}, 6: set()}
    for v, nbrs in expected.items():
        assert counts[v] == len(nbrs)
        assert set(table[v, : counts[v]]) == nbrs
    genome = jnp.array([0, 1, 2, 4, 5, 6], dtype=jnp.int32)
    out = np.asarray(jax.jit(jax.vmap(
        lambda k: ops.neighbour_mutation(k, genome, 1.0, table, counts)
    ))(_keys(4000)))
    for j, v in enumerate(np.asarray(genome)):
        seen = set(np.unique(out[:, j]))
        assert seen == (expected[int(v)] or {int(v)})  # isolated vertices stay put
    # Vertex 1 picks each of its two neighbours about half the time.
    assert abs(np.mean(out[:, 1] == 0) - 0.5) < 4 * np.sqrt(0.25 / 4000)


# ------------------------------------------------------------------ crossover
def test_two_point_crossover_honours_points_exactly():
    a = jnp.arange(30, dtype=jnp.float32).reshape(10, 3)
    b = -1.0 - jnp.arange(30, dtype=jnp.float32).reshape(10, 3)
    keys = _keys(500)
    child_a, child_b = jax.jit(jax.vmap(lambda k: ops.two_point_crossover(k, a, b)))(keys)
    points = np.asarray(jax.jit(jax.vmap(lambda k: ops.crossover_points(k, 30, 2)))(keys))
    fa, fb = np.asarray(a).ravel(), np.asarray(b).ravel()
    for (p1, p2), ca, cb in zip(points, np.asarray(child_a), np.asarray(child_b), strict=True):
        assert 1 <= p1 < p2 <= 29
        assert ca.shape == (10, 3)
        np.testing.assert_array_equal(ca.ravel(), np.concatenate([fa[:p1], fb[p1:p2], fa[p2:]]))
        np.testing.assert_array_equal(cb.ravel(), np.concatenate([fb[:p1], fa[p1:p2], fb[p2:]]))
    # The cuts are a uniform pair of 29 positions, so the first is i with probability
    # proportional to 29 - i; lump the sparse tail (i >= 20) into one cell.
    draw = jax.jit(jax.vmap(lambda k: ops.crossover_points(k, 30, 2)))
    first = np.asarray(draw(_keys(DRAWS)))[:, 0]
    law = np.arange(28, 0, -1) / np.arange(28, 0, -1).sum()
    counts = np.bincount(first, minlength=30)[1:29]
    ok, statistic = _chi_square_ok(np.append(counts[:19], counts[19:].sum()),
                                   np.append(law[:19], law[19:].sum()))
    assert ok, statistic


def test_single_point_crossover_honours_point_exactly():
    a = jnp.arange(20, dtype=jnp.int32).reshape(10, 2)
    b = 100 + a
    keys = _keys(200, seed=3)
    child_a, child_b = jax.jit(jax.vmap(lambda k: ops.single_point_crossover(k, a, b)))(keys)
    points = np.asarray(jax.vmap(lambda k: ops.crossover_points(k, 20, 1))(keys))[:, 0]
    fa, fb = np.asarray(a).ravel(), np.asarray(b).ravel()
    for p, ca, cb in zip(points, np.asarray(child_a), np.asarray(child_b), strict=True):
        assert 1 <= p <= 19
        np.testing.assert_array_equal(ca.ravel(), np.concatenate([fa[:p], fb[p:]]))
        np.testing.assert_array_equal(cb.ravel(), np.concatenate([fb[:p], fa[p:]]))
    assert len(np.unique(points)) == 19


def test_crossover_rejects_too_few_loci_and_shape_mismatch():
    with pytest.raises(ValueError, match="num_loci"):
        ops.two_point_crossover(_keys(1)[0], jnp.zeros(2), jnp.ones(2))
    with pytest.raises(ValueError, match="shape"):
        ops.two_point_crossover(_keys(1)[0], jnp.zeros(5), jnp.ones(6))


# ------------------------------------------------------------------ selection
@pytest.mark.parametrize(
    "fitness, expected",
    [
        ([0.0, 1.0, 2.0, 3.0, 4.0], [0, 1, 2, 3, 4]),  # classic roulette, f / sum f
        ([-2.0, -1.0, 0.0, 2.0], [0, 1, 2, 4]),  # shifted by the minimum
        ([np.nan, 1.0, np.inf, -np.inf, 3.0], [0, 1, 0, 0, 3]),  # failed never drawn
        ([5.0, 5.0, 5.0, np.nan], [1, 1, 1, 0]),  # all equal: uniform over the valid
        ([0.0, 0.0, 0.0], [1, 1, 1]),
        ([np.nan, np.nan], [1, 1]),  # all failed: uniform
    ],
)
def test_roulette_frequencies_match_fitness_proportions(fitness, expected):
    expected = np.asarray(expected, float) / np.sum(expected)
    np.testing.assert_allclose(ops.selection_probabilities(jnp.array(fitness)), expected,
                               atol=1e-6)
    picks = np.asarray(ops.roulette_selection(jax.random.key(1), jnp.array(fitness), DRAWS))
    counts = np.bincount(picks, minlength=len(fitness))
    assert np.all(counts[expected == 0] == 0)
    ok, statistic = _chi_square_ok(counts, expected)
    assert ok, statistic


def test_roulette_failed_mask_overrides_value():
    fitness = jnp.array([10.0, 1.0, 1.0])
    picks = ops.roulette_selection(jax.random.key(2), fitness, DRAWS,
                                   failed=jnp.array([True, False, False]))
    assert not np.any(np.asarray(picks) == 0)


def test_tournament_frequencies_match_rank_law():
    # Binary tournament with replacement among n: rank r (0 best) wins with probability
    # ((n - r)^2 - (n - r - 1)^2) / n^2, the chance that both draws rank >= r minus > r.
    fitness = jnp.array([0.3, 2.0, -1.0, 0.7, 5.0])
    n = 5
    rank = np.argsort(np.argsort(-np.asarray(fitness)))
    law = ((n - rank) ** 2 - (n - rank - 1) ** 2) / n**2
    picks = np.asarray(ops.tournament_selection(jax.random.key(3), fitness, DRAWS, size=2))
    ok, statistic = _chi_square_ok(np.bincount(picks, minlength=n), law)
    assert ok, statistic


def test_tournament_never_selects_failed():
    fitness = jnp.array([np.nan, 0.1, -np.inf, 0.2, np.inf])
    select = jax.jit(ops.tournament_selection, static_argnames=("num", "size"))
    picks = np.asarray(select(jax.random.key(4), fitness, DRAWS, size=3))
    assert set(np.unique(picks)) == {1, 3}
    all_failed = select(jax.random.key(5), jnp.full(4, jnp.nan), 1000, size=3)
    assert len(np.unique(np.asarray(all_failed))) == 4


# ------------------------------------------------------------------ elitism
def test_elites_survive_unchanged():
    population = {"gait": jnp.arange(24.0).reshape(6, 4), "id": jnp.arange(6)}
    fitness = jnp.array([0.5, np.nan, 3.0, 0.5, 9.0, -1.0])
    offspring = jax.tree.map(lambda x: -1 - x, population)
    nxt = jax.jit(lambda p, f, o: ops.with_elites(p, f, o, 3))(population, fitness, offspring)
    # Best first: 4 (9.0), 2 (3.0), then the tie at 0.5 goes to the lower index 0.
    np.testing.assert_array_equal(nxt["id"][:3], [4, 2, 0])
    np.testing.assert_array_equal(nxt["gait"][:3], np.asarray(population["gait"])[[4, 2, 0]])
    np.testing.assert_array_equal(nxt["gait"][3:], np.asarray(offspring["gait"])[:3])
    # Failed ranks last.
    assert int(ops.rank_order(fitness)[-1]) == 1
    with pytest.raises(ValueError, match="num_elites"):
        ops.elite_indices(fitness, 7)


def test_operators_vmap_equals_loop():
    a, b = jnp.zeros((10, 3)), jnp.ones((10, 3))
    keys = _keys(8, seed=9)
    cross = jax.jit(lambda k: ops.two_point_crossover(k, a, b)[0])
    batched = jax.vmap(cross)(keys)
    for k, row in zip(keys, batched, strict=True):
        np.testing.assert_array_equal(cross(k), row)
    mutate = jax.jit(lambda k: ops.gaussian_mutation(k, a, 0.0, 1.0, 0.5, 0.2))
    np.testing.assert_array_equal(mutate(keys[3]), jax.vmap(mutate)(keys)[3])


def test_mean_pairwise_distance_of_known_points():
    # Corners of a unit square: 4 sides of 1 and 2 diagonals of sqrt 2, over 6 pairs.
    square = jnp.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    assert np.isclose(ops.mean_pairwise_distance(square), (4 + 2 * np.sqrt(2)) / 6)
    scaled = square * jnp.array([10.0, 2.0])
    assert np.isclose(ops.mean_pairwise_distance(scaled, jnp.zeros(2), jnp.array([10.0, 2.0])),
                      (4 + 2 * np.sqrt(2)) / 6)


def test_breed_keeps_elites_and_never_breeds_from_the_failed():
    population = jnp.arange(6 * 4, dtype=jnp.float32).reshape(6, 4)
    fitness = jnp.array([1.0, 5.0, np.nan, 3.0, -np.inf, 2.0])
    copy = lambda k, x: x  # no mutation: each child is a parent, or a crossover of two

    @jax.jit
    def step(key, rate):
        return ops.breed(key, population, fitness, num_elites=2, mutate=copy,
                         crossover=ops.two_point_crossover, crossover_rate=rate)

    for seed in range(20):
        out = np.asarray(step(jax.random.key(seed), 0.0))
        np.testing.assert_array_equal(out[:2], np.asarray(population)[[1, 3]])
        rows = {tuple(r) for r in np.asarray(population)[[0, 1, 3, 5]]}
        assert all(tuple(r) in rows for r in out[2:])
        crossed = np.asarray(step(jax.random.key(seed), 1.0))[2:]
        # Every locus still comes from a valid parent, at its own position.
        valid = np.asarray(population)[[0, 1, 3, 5]]
        assert np.all(np.any(crossed[:, None, :] == valid[None, :, :], axis=1))
