"""Genetic-algorithm operators: mutation, crossover, selection and elitism.

Every operator is a pure `jnp` function of one genome (or one population's fitness), takes
its `key` first and keeps static shapes, so it runs inside `jit` and batches with
`jax.vmap` (split the key once per individual). Rates and scales are ordinary (traced)
arguments, so sweeping them never recompiles.

Fitness conventions shared by every selection operator here:

* larger is better;
* a failed evaluation (non-finite fitness, or `failed` set) ranks last and is never
  selected, unless the whole population failed, when selection is uniform;
* ties are broken by index (the lower index ranks higher), so results are deterministic.

The paper (Rieffel et al. 2014, sections 3-5) names per-locus mutation, two-point crossover
(gait and attachment genomes), single-point crossover (grammars), fitness-proportional
selection and elitism; tournament selection is offered beside roulette because it does not
depend on the scale of the fitness.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

# The fitness of a failed evaluation: ranks below every real fitness.
FAILED = -jnp.inf

_BOUNDARIES = ("clip", "reflect")


# -------------------------------------------------------------------- fitness hygiene
def sanitize_fitness(fitness, failed=None) -> Array:
    """Fitness with every failed or non-finite entry replaced by `FAILED` (-inf).

    Args:
        fitness: `f[n]`.
        failed: optional `bool[n]`, evaluations to treat as failed whatever their value.

    Returns:
        `f32[n]`.
    """
    fitness = jnp.asarray(fitness, jnp.float32)
    bad = ~jnp.isfinite(fitness)
    if failed is not None:
        bad = bad | jnp.asarray(failed, bool)
    return jnp.where(bad, FAILED, fitness)


def rank_order(fitness, failed=None) -> Array:
    """Indices of the population sorted best first; failed last; ties by lower index."""
    f = sanitize_fitness(fitness, failed)
    return jnp.argsort(-f, stable=True).astype(jnp.int32)


# -------------------------------------------------------------------- mutation
def _reflect(x, lower, upper):
    # Fold x into [lower, upper] with a triangle wave, so several reflections are handled.
    width = upper - lower
    period = 2.0 * width
    y = jnp.mod(x - lower, jnp.where(period > 0, period, 1.0))
    y = jnp.where(y > width, period - y, y)
    return jnp.where(width > 0, lower + y, lower)


def gaussian_mutation(key, genome, lower, upper, rate, scale, boundary: str = "clip"):
    """Per-locus Gaussian mutation within bounds.

    Each locus independently, with probability `rate`, gets `N(0, (scale * (upper -
    lower))^2)` added and is brought back into `[lower, upper]` by clipping or reflection.
    Loci that are not mutated are returned unchanged.

    Args:
        key: PRNG key.
        genome: `f[...]`, any shape.
        lower: lower bounds, broadcastable to `genome`.
        upper: upper bounds, broadcastable to `genome`.
        rate: probability in [0, 1] that a locus mutates.
        scale: standard deviation as a fraction of the range `upper - lower`.
        boundary: "clip" (onto the violated bound) or "reflect" (mirrored back inside).

    Returns:
        The mutated genome, same shape and dtype.

    Raises:
        ValueError: unknown `boundary`.
    """
    if boundary not in _BOUNDARIES:
        raise ValueError(f"boundary must be one of {_BOUNDARIES}, got {boundary!r}")
    genome = jnp.asarray(genome)
    lower = jnp.broadcast_to(jnp.asarray(lower, genome.dtype), genome.shape)
    upper = jnp.broadcast_to(jnp.asarray(upper, genome.dtype), genome.shape)
    key_where, key_noise = jax.random.split(key)
    where = jax.random.bernoulli(key_where, rate, genome.shape)
    noise = jax.random.normal(key_noise, genome.shape, genome.dtype) * scale * (upper - lower)
    moved = genome + noise
    moved = jnp.clip(moved, lower, upper) if boundary == "clip" else _reflect(moved, lower, upper)
    # Clipping once more guards reflect against round-off just outside the range.
    moved = jnp.clip(moved, lower, upper)
    return jnp.where(where, moved, genome)


def candidate_mutation(key, genome, rate, candidates, num_candidates=None):
    """Per-locus integer mutation: a mutated locus takes a random entry of `candidates`.

    With `candidates = mesh.surface_vertices(mesh)` this moves an attachment vertex to a
    random surface vertex.

    Args:
        key: PRNG key.
        genome: `i[...]`, any shape.
        rate: probability that a locus mutates.
        candidates: `i[C]`, possibly padded; only the first `num_candidates` are drawn.
        num_candidates: how many leading entries of `candidates` are real (traced int);
            all of them when None.

    Returns:
        The mutated genome, same shape and dtype.
    """
    genome = jnp.asarray(genome)
    candidates = jnp.asarray(candidates)
    count = candidates.shape[0] if num_candidates is None else num_candidates
    key_where, key_pick = jax.random.split(key)
    where = jax.random.bernoulli(key_where, rate, genome.shape)
    pick = _uniform_index(key_pick, genome.shape, count)
    return jnp.where(where, candidates[pick].astype(genome.dtype), genome)


def neighbour_mutation(key, genome, rate, neighbours, num_neighbours):
    """Per-locus integer mutation: a mutated vertex index moves to one of its neighbours.

    Args:
        key: PRNG key.
        genome: `i[...]` vertex indices.
        rate: probability that a locus mutates.
        neighbours: `i[V, D]` padded neighbour table (see `neighbour_table`).
        num_neighbours: `i[V]`, real entries per row; a vertex with none stays put.

    Returns:
        The mutated genome, same shape and dtype.
    """
    genome = jnp.asarray(genome)
    neighbours = jnp.asarray(neighbours)
    count = jnp.asarray(num_neighbours)[genome]
    key_where, key_pick = jax.random.split(key)
    where = jax.random.bernoulli(key_where, rate, genome.shape) & (count > 0)
    pick = _uniform_index(key_pick, genome.shape, jnp.maximum(count, 1))
    return jnp.where(where, neighbours[genome, pick].astype(genome.dtype), genome)


def _uniform_index(key, shape, count):
    # floor(u * count) is uniform over 0..count-1 and, unlike randint, accepts a traced
    # per-element count; the clip guards u * count rounding up to count.
    u = jax.random.uniform(key, shape)
    return jnp.clip(jnp.floor(u * count).astype(jnp.int32), 0, jnp.maximum(count - 1, 0))


def neighbour_table(edges, num_vertices: int, vertices=None, edge_mask=None):
    """Padded vertex-neighbour table from an edge list (NumPy, host).

    Args:
        edges: `i[E, 2]` undirected edges (e.g. `mesh.edges`).
        num_vertices: rows of the table (e.g. `mesh.max_vertices`).
        vertices: optional subset of vertex indices (e.g. the surface vertices); only edges
            with both ends in it count, so a walk never leaves the subset.
        edge_mask: optional `bool[E]`, which edges are real.

    Returns:
        `(table i32[num_vertices, D], counts i32[num_vertices])`, rows padded with -1, `D`
        the largest degree (at least 1).
    """
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    if edge_mask is not None:
        edges = edges[np.asarray(edge_mask, bool)]
    if edges.size and (edges.min() < 0 or edges.max() >= num_vertices):
        raise ValueError(
            f"edges index vertices in [{edges.min()}, {edges.max()}], "
            f"expected [0, {num_vertices - 1}]"
        )
    if vertices is not None:
        inside = np.zeros(num_vertices, bool)
        inside[np.asarray(vertices, dtype=np.int64)] = True
        edges = edges[inside[edges[:, 0]] & inside[edges[:, 1]]]
    both = np.concatenate([edges, edges[:, ::-1]])
    both = np.unique(both[both[:, 0] != both[:, 1]], axis=0)
    counts = np.bincount(both[:, 0], minlength=num_vertices).astype(np.int32)
    width = max(int(counts.max(initial=0)), 1)
    table = np.full((num_vertices, width), -1, dtype=np.int32)
    # `both` is sorted by its first column, so a row's slot is its offset in that run.
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    slot = np.arange(len(both)) - starts[both[:, 0]]
    table[both[:, 0], slot] = both[:, 1]
    return table, counts


# -------------------------------------------------------------------- crossover
def crossover_points(key, num_loci: int, num_points: int) -> Array:
    """Distinct cut points, sorted, uniform over `1 .. num_loci - 1`.

    A cut at `p` falls between loci `p - 1` and `p`; points in this range guarantee that
    both parents contribute. The crossover functions below draw their points with exactly
    this call on their key, so a caller can recover them.

    Raises:
        ValueError: fewer than `num_points + 1` loci.
    """
    if num_loci < num_points + 1:
        raise ValueError(
            f"num_loci must be at least {num_points + 1} for {num_points} cut points, "
            f"got {num_loci}"
        )
    points = jax.random.choice(key, num_loci - 1, (num_points,), replace=False) + 1
    return jnp.sort(points).astype(jnp.int32)


def _segment_swap(a, b, inside_b):
    flat_a, flat_b = jnp.ravel(a), jnp.ravel(b)
    child_a = jnp.where(inside_b, flat_b, flat_a).reshape(a.shape)
    child_b = jnp.where(inside_b, flat_a, flat_b).reshape(b.shape)
    return child_a, child_b


def two_point_crossover(key, a, b):
    """Two-point crossover on the flattened locus axis.

    With cut points `p1 < p2 = crossover_points(key, a.size, 2)`, the children are
    `a[:p1] b[p1:p2] a[p2:]` and `b[:p1] a[p1:p2] b[p2:]` (flattened, reshaped back).

    Args:
        key: PRNG key.
        a, b: parent genomes of one shape (at least 3 loci).

    Returns:
        `(child_a, child_b)`.
    """
    a, b = jnp.asarray(a), jnp.asarray(b)
    if a.shape != b.shape:
        raise ValueError(f"parents must share a shape, got {a.shape} and {b.shape}")
    p = crossover_points(key, a.size, 2)
    locus = jnp.arange(a.size)
    return _segment_swap(a, b, (locus >= p[0]) & (locus < p[1]))


def single_point_crossover(key, a, b):
    """Single-point crossover on the flattened locus axis.

    With `p = crossover_points(key, a.size, 1)[0]` the children are `a[:p] b[p:]` and
    `b[:p] a[p:]`. Grammars cut between whole rules instead (`lsystem.crossover`).
    """
    a, b = jnp.asarray(a), jnp.asarray(b)
    if a.shape != b.shape:
        raise ValueError(f"parents must share a shape, got {a.shape} and {b.shape}")
    p = crossover_points(key, a.size, 1)[0]
    return _segment_swap(a, b, jnp.arange(a.size) >= p)


# -------------------------------------------------------------------- selection
def selection_probabilities(fitness, failed=None) -> Array:
    """Fitness-proportional (roulette) selection probabilities.

    Non-negative fitness is used as it is (classic roulette: `p_i = f_i / sum f`). When
    some fitness is negative, all are shifted by the minimum so the worst scores 0. If the
    weights sum to zero (all equal) selection is uniform over the individuals that did not
    fail; if every individual failed it is uniform over all.

    Args:
        fitness: `f[n]`.
        failed: optional `bool[n]`.

    Returns:
        `f32[n]` summing to 1; zero for failed individuals (unless all failed).
    """
    f = sanitize_fitness(fitness, failed)
    ok = jnp.isfinite(f)
    low = jnp.min(jnp.where(ok, f, jnp.inf))
    shift = jnp.minimum(jnp.where(jnp.isfinite(low), low, 0.0), 0.0)
    weight = jnp.where(ok, f - shift, 0.0)
    total = jnp.sum(weight)
    num_ok = jnp.sum(ok)
    uniform_ok = ok / jnp.maximum(num_ok, 1)
    uniform_all = jnp.full_like(f, 1.0 / f.shape[0])
    return jnp.where(
        total > 0,
        weight / jnp.where(total > 0, total, 1.0),
        jnp.where(num_ok > 0, uniform_ok, uniform_all),
    )


def roulette_selection(key, fitness, num: int, failed=None) -> Array:
    """Draw `num` parent indices with replacement, proportionally to fitness.

    See `selection_probabilities` for zero, negative and failed fitness.
    """
    p = selection_probabilities(fitness, failed)
    logits = jnp.where(p > 0, jnp.log(jnp.where(p > 0, p, 1.0)), -jnp.inf)
    return jax.random.categorical(key, logits, shape=(num,)).astype(jnp.int32)


def tournament_selection(key, fitness, num: int, size: int = 2, failed=None):
    """Draw `num` parent indices, each the best of `size` contestants drawn uniformly.

    Contestants are drawn (with replacement) among the individuals that did not fail, so a
    failed one is never selected unless all failed. Ties go to the lower index.

    Returns:
        `i32[num]`.
    """
    if size < 1:
        raise ValueError(f"size must be at least 1, got {size}")
    f = sanitize_fitness(fitness, failed)
    ok = jnp.isfinite(f)
    logits = jnp.where(ok | ~jnp.any(ok), 0.0, -jnp.inf)
    contestants = jax.random.categorical(key, logits, shape=(num, size))
    # Rank position of each contestant: a total order, so the argmin is the unique best.
    position = jnp.argsort(rank_order(f))
    winner = jnp.argmin(position[contestants], axis=1)
    return jnp.take_along_axis(contestants, winner[:, None], axis=1)[:, 0].astype(jnp.int32)


# -------------------------------------------------------------------- elitism
def elite_indices(fitness, num_elites: int, failed=None) -> Array:
    """Indices of the `num_elites` best individuals, best first (failed last)."""
    n = jnp.shape(fitness)[0]
    if not 0 <= num_elites <= n:
        raise ValueError(f"num_elites must be in [0, {n}], got {num_elites}")
    return rank_order(fitness, failed)[:num_elites]


def with_elites(population, fitness, offspring, num_elites: int, failed=None):
    """Next population: the `num_elites` best, unchanged, then offspring.

    Args:
        population: pytree whose leaves have a leading population axis `n`.
        fitness: `f[n]` of `population`.
        offspring: pytree like `population` with at least `n - num_elites` rows; the
            first `n - num_elites` are used.
        num_elites: static count.

    Returns:
        Pytree like `population`: rows `0..num_elites-1` are the elites, best first.
    """
    n = jnp.shape(fitness)[0]
    elites = elite_indices(fitness, num_elites, failed)

    def merge(old, new):
        if new.shape[0] < n - num_elites:
            raise ValueError(
                f"offspring must have at least {n - num_elites} rows, got {new.shape[0]}"
            )
        return jnp.concatenate([old[elites], new[: n - num_elites]], axis=0)

    return jax.tree.map(merge, population, offspring)


def mean_pairwise_distance(population, lower=None, upper=None) -> Array:
    """Mean Euclidean distance between distinct individuals (diversity of real genomes).

    Args:
        population: `f[n, ...]`.
        lower, upper: optional bounds; loci are then scaled to [0, 1] first so that loci
            with large ranges (periods in steps) do not drown the others (duty).
    """
    x = jnp.asarray(population, jnp.float32).reshape(jnp.shape(population)[0], -1)
    if lower is not None and upper is not None:
        lo = jnp.broadcast_to(jnp.asarray(lower, jnp.float32), population.shape[1:]).ravel()
        hi = jnp.broadcast_to(jnp.asarray(upper, jnp.float32), population.shape[1:]).ravel()
        x = (x - lo) / jnp.where(hi > lo, hi - lo, 1.0)
    n = x.shape[0]
    diff = x[:, None, :] - x[None, :, :]
    # sqrt of a zero sum has an infinite gradient; the where keeps this usable under grad.
    sq = jnp.sum(diff * diff, axis=-1)
    d = jnp.where(sq > 0, jnp.sqrt(jnp.where(sq > 0, sq, 1.0)), 0.0)
    return jnp.sum(d) / jnp.maximum(n * (n - 1), 1)




# -------------------------------------------------------------------- one GA step
_SELECTIONS = ("tournament", "roulette")


def select(key, fitness, num: int, selection: str = "tournament", tournament_size: int = 3,
           failed=None) -> Array:
    """Parent indices `i32[num]` by `selection` ("tournament" or "roulette")."""
    if selection == "tournament":
        return tournament_selection(key, fitness, num, tournament_size, failed)
    if selection == "roulette":
        return roulette_selection(key, fitness, num, failed)
    raise ValueError(f"selection must be one of {_SELECTIONS}, got {selection!r}")


def breed(
    key,
    population,
    fitness,
    *,
    num_elites: int,
    mutate,
    crossover,
    crossover_rate,
    selection: str = "tournament",
    tournament_size: int = 3,
    failed=None,
):
    """One generational GA step: the elites unchanged, then mutated (crossed-over) offspring.

    Each offspring: two parents by `selection`; with probability `crossover_rate` the first
    child of `crossover(key, a, b)`, else a copy of the first parent; then `mutate(key, g)`.

    Args:
        key: PRNG key.
        population: array `[n, ...]` (one genome per row).
        fitness: `f[n]` of `population`.
        num_elites: static count of survivors.
        mutate: `(key, genome) -> genome`.
        crossover: `(key, a, b) -> (child_a, child_b)`.
        crossover_rate: probability of crossover (traced).
        selection, tournament_size: see `select`.

    Returns:
        The next population, same shape: rows `0..num_elites-1` the elites, best first.
    """
    n = jnp.shape(fitness)[0]
    num_offspring = n - num_elites
    if num_offspring <= 0:
        return with_elites(population, fitness, population, num_elites, failed)
    key_select, key_cross, key_coin, key_mutate = jax.random.split(key, 4)
    parents = select(key_select, fitness, 2 * num_offspring, selection, tournament_size, failed)
    first, second = population[parents[:num_offspring]], population[parents[num_offspring:]]
    crossed = jax.vmap(lambda k, a, b: crossover(k, a, b)[0])(
        jax.random.split(key_cross, num_offspring), first, second)
    coin = jax.random.bernoulli(key_coin, crossover_rate, (num_offspring,))
    coin = coin.reshape((num_offspring,) + (1,) * (first.ndim - 1))
    children = jnp.where(coin, crossed, first)
    children = jax.vmap(mutate)(jax.random.split(key_mutate, num_offspring), children)
    return with_elites(population, fitness, children, num_elites, failed)


__all__ = [
    "FAILED",
    "breed",
    "select",
    "candidate_mutation",
    "crossover_points",
    "elite_indices",
    "gaussian_mutation",
    "mean_pairwise_distance",
    "neighbour_mutation",
    "neighbour_table",
    "rank_order",
    "roulette_selection",
    "sanitize_fitness",
    "selection_probabilities",
    "single_point_crossover",
    "tournament_selection",
    "two_point_crossover",
    "with_elites",
]
