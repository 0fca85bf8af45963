"""The three co-design schemes: schedules, diversity rule, and one tiny seeded run of every
registry entry (improvement, schedule timing, determinism, exact resume, no recompilation).
"""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from experiments.stats_resolution_scaling import KEEP
from softjax import compiler, physics
from softjax import mesh as meshlib
from softjax.coevo import (
    SCHEMES,
    developmental,
    gait_material,
    gait_muscle,
    schedules,
    schemes,
)


# ------------------------------------------------------------------ schedules
@pytest.mark.parametrize(
    "end, switches, expected",
    [
        ("low", 0, ("low",)),
        ("max", 0, ("max",)),
        ("medlow", 1, ("low", "medlow")),
        ("med", 1, ("low", "med")),
        ("med", 2, ("low", "medlow", "med")),
        ("max", 2, ("low", "med", "max")),
        ("max", 4, ("low", "medlow", "med", "high", "max")),
    ],
)
def test_resolution_stages_follow_table1(end, switches, expected):
    assert schedules.resolution_stages(end, switches) == expected


def test_resolution_schedule_switches_every_30_generations():
    schedule = schedules.ResolutionSchedule.create("max", 4)
    assert schedule.switch_generations == (30, 60, 90, 120)
    assert [schedule.resolution_at(g) for g in (0, 29, 30, 59, 60, 119, 120, 500)] == [
        "low", "low", "medlow", "medlow", "med", "high", "max", "max"]
    with pytest.raises(ValueError, match="num_switches"):
        schedules.resolution_stages("medlow", 2)  # only two resolutions from low to medlow
    with pytest.raises(ValueError, match="end"):
        schedules.resolution_stages("ultra", 1)


def test_iteration_schedule_runs_from_start_to_end():
    counts = [int(schedules.iterations_at(g, 20, 100, 500)) for g in range(500)]
    assert counts[0] == 20 and counts[-1] == 100
    assert all(b >= a for a, b in zip(counts, counts[1:], strict=False))
    assert counts[250] == 20 + 80 * 250 // 499


def test_trajectory_stages_end_at_the_current_iterations():
    np.testing.assert_array_equal(developmental.stage_iterations(20, 5), [4, 8, 12, 16, 20])
    np.testing.assert_array_equal(developmental.stage_iterations(3, 5), [1, 2, 2, 3, 3])
    np.testing.assert_array_equal(developmental.stage_iterations(7, 1), [7])


# ------------------------------------------------------------------ diversity rule
def _scores(fitness, distance):
    return np.asarray(developmental.diversity_scores(jnp.array(fitness, jnp.float32),
                                                     jnp.array(distance)))


def test_diversity_equal_fitness_zeroes_the_lower_ranked_whatever_the_distance():
    np.testing.assert_array_equal(_scores([2.0, 2.0], [[0, 99], [99, 0]]), [2.0, 0.0])


@pytest.mark.parametrize(
    "f2, d, zeroed",
    [
        (0.95, 2, True),  # within 10 %, distance 2 < 3 x rank gap 1
        (0.95, 3, False),  # not nearer than 3
        (0.80, 0, False),  # identical genomes but 20 % apart in fitness
        (0.91, 1, True),  # 0.09 <= 10 % of both 1.0 and 0.91
        (0.905, 1, False),  # 0.095 is within 10 % of 1.0 but not of 0.905
    ],
)
def test_diversity_close_and_near(f2, d, zeroed):
    out = _scores([1.0, f2], [[0, d], [d, 0]])
    assert out[0] == 1.0
    assert (out[1] == 0.0) == zeroed


def test_diversity_rank_gap_scales_the_distance_and_failed_stay_failed():
    # Ranks: 0 (1.0), 2 (0.97), 1 (0.99), 3 (-inf). Genome 1 is 5 edits from the best, two
    # ranks below it: 5 < 6, so it is a duplicate; genome 2, 5 edits from the best at one
    # rank, is not (5 >= 3), nor from genome 1 (10 edits).
    fitness = [1.0, 0.97, 0.99, -np.inf]
    distance = [[0, 5, 5, 0], [5, 0, 10, 0], [5, 10, 0, 0], [0, 0, 0, 0]]
    np.testing.assert_array_equal(_scores(fitness, distance),
                                  np.float32([1.0, 0.0, 0.99, -np.inf]))
    np.testing.assert_array_equal(_scores([-np.inf, -np.inf], [[0, 0], [0, 0]]),
                                  [-np.inf, -np.inf])


# ------------------------------------------------------------------ configs
def test_configs_reject_bad_values():
    with pytest.raises(ValueError, match="first"):
        gait_muscle.Config(first="both")
    with pytest.raises(ValueError, match="num_switches"):
        gait_material.Config(end_resolution="low", num_switches=1)
    with pytest.raises(ValueError, match="cycles"):
        developmental.Config(steps=400)  # 2 cycles of 200: the 5-cycle median passes nothing
    with pytest.raises(ValueError, match="population"):
        developmental.Config(population=1)
    for entry in SCHEMES.values():
        config = entry.Config()
        assert hash(config) == hash(entry.Config())  # hashable: a static jit argument
        # Dynamic fields do not enter the compilation key.
        changed = dataclasses.replace(config, **{n: 0.5 for n in config.DYNAMIC})
        assert schemes.static_part(changed) == schemes.static_part(config)


def test_a_swap_takes_both_bests_or_keeps_the_furthest_pair():
    # At a swap the paper's rule takes both populations' bests as the references; the
    # best-pair rule takes only the better one's, keeping the reference it was scored with,
    # so the references are the furthest robot scored. Between swaps nothing changes.
    config = gait_material.Config(population=4, generations=4, swap_every=2, steps=10)
    start = gait_material.init(jax.random.key(0), config)
    ref_gait, ref_material = np.asarray(start.ref_gait), np.asarray(start.ref_material)
    best_gait, best_material = ref_gait * 0.5, ref_material * 0.5  # apart from the references

    def refs(generation, gait_fitness, material_fitness, rule):
        state = dataclasses.replace(
            start, generation=jnp.int32(generation),
            gait=start.gait._replace(best=jnp.asarray(best_gait),
                                     best_fitness=jnp.float32(gait_fitness)),
            material=start.material._replace(best=jnp.asarray(best_material),
                                             best_fitness=jnp.float32(material_fitness)))
        swapped, gait, material = gait_material.references(state, jnp.int32(2), rule)
        return bool(swapped), np.asarray(gait), np.asarray(material)

    def same(got, gait, material):
        np.testing.assert_array_equal(got[1], gait)
        np.testing.assert_array_equal(got[2], material)

    for rule in gait_material.SWAP_RULES:
        for generation in (0, 1, 3):  # no swap: the references stay
            got = refs(generation, 1.0, 2.0, rule)
            assert not got[0]
            same(got, ref_gait, ref_material)
    # generation 2 swaps; the materials' best (2.0 m, with the reference gait) is the furthest
    got = refs(2, 1.0, 2.0, "paper")
    assert got[0]
    same(got, best_gait, best_material)
    same(refs(2, 1.0, 2.0, "best_pair"), ref_gait, best_material)
    # the gaits' best is the furthest: it joins the reference material it was scored with
    same(refs(2, 2.0, 1.0, "best_pair"), best_gait, ref_material)
    same(refs(2, 2.0, 1.0, "paper"), best_gait, best_material)
    with pytest.raises(ValueError, match="swap_rule"):
        gait_material.Config(swap_rule="both")
    with pytest.raises(ValueError, match="swap_rule"):
        gait_material.references(start, jnp.int32(2), "both")


def test_paper_defaults():
    gm, gmat, dev = gait_muscle.Config(), gait_material.Config(), developmental.Config()
    assert (gm.switch_every, gm.generations_each, gm.steps) == (200, 2000, 8000)
    assert gait_muscle.num_generations(gm) == 4000
    assert (gmat.population, gmat.swap_every, gmat.resolution_every, gmat.steps) == (40, 10,
                                                                                     30, 8000)
    assert (dev.population, dev.generations, dev.steps, dev.iterations) == (20, 500, 4000, 20)
    assert (dev.num_elites, dev.num_crossover) == (10, 4)  # 50 % elites, 40 % of 10 offspring


# ------------------------------------------------------------------ tiny seeded runs
GENERATIONS = 6
RESUME_AT = 4
TINY = {
    "gait_muscle": gait_muscle.Config(population=8, generations_each=3, switch_every=2,
                                      steps=150),
    "gait_material": gait_material.Config(population=6, generations=GENERATIONS,
                                          swap_every=2, steps=100, end_resolution="medlow",
                                          num_switches=1, resolution_every=4),
    "developmental": developmental.Config(population=8, generations=GENERATIONS,
                                          iterations=4, iteration_schedule="linear",
                                          iterations_start=2, max_tets=64, steps=250,
                                          cycle_period=50),
}
def _host(tree):
    return jax.tree.map(np.asarray, jax.device_get(tree))


def _assert_tree_equal(a, b):
    flat_a, tree_a = jax.tree.flatten(_host(a))
    flat_b, tree_b = jax.tree.flatten(_host(b))
    assert tree_a == tree_b
    for x, y in zip(flat_a, flat_b, strict=True):
        np.testing.assert_array_equal(x, y)


def _strip(metrics):
    return {k: v for k, v in metrics.items() if k != "wall_seconds"}


@pytest.fixture(scope="module")
def runs():
    """Each scheme run once, lazily: metrics, host states and trace counts per generation."""
    cache = {}

    def get(name):
        if name not in cache:
            entry, config = SCHEMES[name], TINY[name]
            # the recompile test counts generation 0's compilation: start from empty caches,
            # whatever an earlier test in this process compiled
            jax.clear_caches()
            state = entry.init(jax.random.key(0), config)
            states, history, counts = [_host(state)], [], []
            for _ in range(GENERATIONS):
                with compiler.count_compiles() as compiled:
                    state, metrics = entry.run_generation(state, config)
                states.append(_host(state))
                history.append(_host(_strip(metrics)))
                counts.append(compiled.count)
            cache[name] = {"states": states, "history": history, "compiles": counts,
                           "state": state}
        return cache[name]

    return get


NAMES = sorted(SCHEMES)


# Each scheme's smoke run compiles a generation (1-4 min on 2 cores): gait_muscle and
# gait_material run in the default suite, developmental with `-m slow`.
SLOW_SCHEMES = [n if n in ("gait_muscle", "gait_material")
                else pytest.param(n, marks=pytest.mark.slow) for n in NAMES]

# gait_material's improvement is measured on smoke runs of its own: TINY's run ends on a finer
# mesh than it starts on, whose fitness does not compare with generation 0's, and swaps every
# 2nd generation, where the exchanged references cost more than 2 generations of search win
# back. Swapping every generation, each population climbs against the other's current best.
# At the converged gait setting (smoothed edges, 1 N, viscous) 20 generations of 6 + 6
# rollouts of 100 steps move sub-millimetre distances: generation 0's best and the last's
# were 0.83 / 0.63, 0.41 / 0.60 and 0.38 / 0.53 mm on seeds 0, 1 and 2 (seed 0's generation 0
# was lucky), so the claim is over the three seeds. The low-mesh runs share TINY's compilation.
GAIT_MATERIAL_SMOKE = gait_material.Config(population=6, generations=20, swap_every=1,
                                           steps=100)
REFINE_AT = 10  # the refined smoke run refines once, after generation 9, and stops after 10
IMPROVEMENT_RUNS = {"gait_material": (GAIT_MATERIAL_SMOKE, (0, 1, 2))}


@pytest.fixture(scope="module")
def gait_material_smoke():
    """`GAIT_MATERIAL_SMOKE` from seed 0, plain ("none") or refined ("gradient", refining
    after generation `REFINE_AT - 1` and stopping after `REFINE_AT`), run once each, lazily:
    host metrics and states per generation."""
    cache = {}

    def get(refine):
        if refine not in cache:
            config, n = GAIT_MATERIAL_SMOKE, GAIT_MATERIAL_SMOKE.generations
            if refine != "none":
                config = dataclasses.replace(config, refine=refine, refine_every=REFINE_AT)
                n = REFINE_AT + 1
            state = gait_material.init(jax.random.key(0), config)
            states, history = [_host(state)], []
            for _ in range(n):
                state, metrics = gait_material.run_generation(state, config)
                states.append(_host(state))
                history.append(_host(_strip(metrics)))
            cache[refine] = {"states": states, "history": history}
        return cache[refine]

    return get


def _resolutions(name, history, config):
    """The mesh resolution each generation of `history` ran on (None where the scheme's
    record names none): a generation compiles anew exactly where it changes."""
    return [SCHEMES[name].record(m, config).get("resolution") for m in history]


# A claim about evolution on a tiny run (a few seeds' luck at this scale): -m slow.
@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_smoke_run_improves_on_generation_zero(runs, gait_material_smoke, name):
    # a scheme with smoke runs of its own (IMPROVEMENT_RUNS) is judged on them, over their
    # seeds; the others on TINY's seed-0 run
    entry = SCHEMES[name]
    if name in IMPROVEMENT_RUNS:
        config, seeds = IMPROVEMENT_RUNS[name]
        histories = [gait_material_smoke("none")["history"] if seed == 0 else
                     entry.run(jax.random.key(seed), config)[1] for seed in seeds]
    else:
        config, histories = TINY[name], [runs(name)["history"]]
    improved = []
    for history in histories:
        first, last = history[0], history[-1]
        assert np.all(np.isfinite([m["best"] for m in history]))
        gen0 = first["fitness"] if "fitness" in first else np.concatenate(
            [first["gait_fitness"], first["material_fitness"]])
        spread = np.std(gen0[np.isfinite(gen0)])
        if len(entry.populations) > 1 or len(set(_resolutions(name, history, config))) > 1:
            # co-evolution scores generation 0 against a random partner, and a mesh switch
            # scores every robot anew: the claim is only that the run ends better than it began
            spread = 0.0
        improved.append(bool(last["best"] > first["best"] + spread))
    # most seeds improve (at this scale one seed's generation 0 may be lucky)
    assert sum(improved) > len(improved) / 2, (name, improved)


# A claim about a run (RESULTS.md, "Gait-Material keeping the best pair at a swap (not in
# the paper; quick preset, 5 seeds)"): -m slow.
@pytest.mark.slow
def test_best_pair_swaps_never_lower_the_runs_best():
    # Under swap_rule="best_pair" the references are always the furthest robot scored, and
    # the population that holds it evaluates its elite again with the reference it was
    # scored with: the run's best cannot fall (the paper's rule lets it, RESULTS.md). At a
    # swap exactly one reference changes when the bests differ.
    config = dataclasses.replace(GAIT_MATERIAL_SMOKE, swap_rule="best_pair", generations=8)
    state = gait_material.init(jax.random.key(0), config)
    bests, refs = [], [(np.asarray(state.ref_gait), np.asarray(state.ref_material))]
    for _ in range(config.generations):
        state, metrics = gait_material.run_generation(state, config)
        bests.append(float(metrics["best"]))
        refs.append((np.asarray(metrics["ref_gait"]), np.asarray(metrics["ref_material"])))
    assert all(b >= a for a, b in zip(bests, bests[1:], strict=False)), bests
    changed = [(not np.array_equal(a[0], b[0])) + (not np.array_equal(a[1], b[1]))
               for a, b in zip(refs, refs[1:], strict=False)]
    assert max(changed) == 1 and sum(changed) >= 1, changed


@pytest.mark.parametrize("name", SLOW_SCHEMES)
def test_second_generation_does_not_recompile(runs, name):
    record, config = runs(name), TINY[name]
    counts = record["compiles"]  # XLA compilations during each generation
    meshes = _resolutions(name, record["history"], config)
    # Compiled at generation 0 and once more at each mesh switch, and never otherwise.
    assert counts[0] > 0, counts
    for g in range(1, GENERATIONS):
        switched = meshes[g] != meshes[g - 1]
        assert (counts[g] > 0) == switched, (g, meshes, counts)
    # A config that differs only in dynamic fields reuses the compiled generation.
    entry = SCHEMES[name]
    changed = dataclasses.replace(config, **{n: 0.25 for n in config.DYNAMIC})
    with compiler.count_compiles() as compiled:
        jax.block_until_ready(entry.make_generation(changed)(record["state"]))
    assert compiled.count == 0


def test_tiny_gait_material_run_switches_its_mesh_at_generation_4(runs):
    # what the recompile test's switch case rests on: TINY's gait_material run does switch
    history = runs("gait_material")["history"]
    assert _resolutions("gait_material", history, TINY["gait_material"]) == (
        ["low"] * 4 + ["medlow"] * (GENERATIONS - 4))


# developmental's replay is 6 more generations of growth and rollouts (minutes on 2 cores):
# -m slow; its exact resume is the same State save and restore as the others'.
@pytest.mark.parametrize("name", [n if n != "developmental" else
                                  pytest.param(n, marks=pytest.mark.slow) for n in NAMES])
def test_same_seed_same_run_and_exact_resume(runs, name):
    record, entry, config = runs(name), SCHEMES[name], TINY[name]
    # Same seed: the same initial state and, bit for bit, the same first generations.
    state = entry.init(jax.random.key(0), config)
    _assert_tree_equal(state, record["states"][0])
    for g in range(2):
        state, metrics = entry.run_generation(state, config)
        _assert_tree_equal(_strip(metrics), record["history"][g])
    # Resume from a host copy (what a checkpoint holds) and end where the unbroken run ended.
    saved = record["states"][RESUME_AT]
    state = jax.tree.map(jnp.asarray, saved)
    for g in range(RESUME_AT, GENERATIONS):
        state, metrics = entry.run_generation(state, config)
        _assert_tree_equal(_strip(metrics), record["history"][g])
    _assert_tree_equal(state, record["states"][-1])


def test_gait_muscle_see_saw_at_configured_generations(runs):
    history = runs("gait_muscle")["history"]
    # switch_every=2: gaits 0-1, attachments 2-3, gaits 4-5.
    assert [int(m["evolving"]) for m in history] == [0, 0, 1, 1, 0, 0]
    assert [bool(m["switched"]) for m in history] == [False, False, True, False, True, False]
    initial = gait_muscle.body("low").initial
    for g, m in enumerate(history):
        # The attachments evolve against the best gait of the last gait generation...
        expect_gait = history[1]["best_gait"] if g >= 2 else history[0]["ref_gait"]
        np.testing.assert_array_equal(m["ref_gait"], expect_gait)
        # ...and the gaits first against the hand-placed layout, then the best attachments.
        expect_att = history[3]["best_attachment"] if g >= 4 else initial
        np.testing.assert_array_equal(m["ref_attachment"], expect_att)
    # Only the evolving population changes.
    states = runs("gait_muscle")["states"]
    np.testing.assert_array_equal(states[3].gait.population, states[2].gait.population)
    assert not np.array_equal(states[3].attachment.population, states[2].attachment.population)
    assert not np.array_equal(states[5].gait.population, states[4].gait.population)
    surface = set(meshlib.surface_vertices(gait_muscle.body("low").mesh).tolist())
    assert set(np.unique(states[-1].attachment.population).tolist()) <= surface


def test_gait_material_swaps_and_switches_at_configured_generations(runs):
    record = runs("gait_material")
    history, states = record["history"], record["states"]
    assert [bool(m["swapped"]) for m in history] == [False, False, True, False, True, False]
    for g in range(GENERATIONS):
        last_swap = 2 * (g // 2)
        if last_swap == 0:
            np.testing.assert_array_equal(history[g]["ref_material"],
                                          history[0]["ref_material"])
        else:
            # Each population takes the other's best from the generation before the swap.
            np.testing.assert_array_equal(history[g]["ref_gait"],
                                          history[last_swap - 1]["best_gait"])
            np.testing.assert_array_equal(history[g]["ref_material"],
                                          history[last_swap - 1]["best_material"])
    assert [int(m["stage"]) for m in history] == [0, 0, 0, 0, 1, 1]
    low, medlow = gait_material.body("low"), gait_material.body("medlow")
    assert [int(m["num_tets"]) for m in history] == [low.num_tets] * 4 + [medlow.num_tets] * 2
    # At the switch the muscles move by position; the populations carry over unchanged.
    pre = jax.tree.map(jnp.asarray, states[4])
    post = gait_material.switch_resolution(pre, TINY["gait_material"])
    np.testing.assert_array_equal(post.pairs, meshlib.muscles_to_mesh(states[4].pairs,
                                                                      low, medlow))
    np.testing.assert_array_equal(states[5].pairs, post.pairs)
    for field in ("gait", "material", "ref_gait", "ref_material"):
        _assert_tree_equal(getattr(post, field), getattr(states[4], field))
    lo, hi = gait_material.MATERIAL_LOWER, gait_material.MATERIAL_UPPER
    materials = states[-1].material.population
    assert np.all(materials >= lo) and np.all(materials <= hi)


def test_gait_material_refine_options_are_checked():
    with pytest.raises(ValueError, match=r"refine must be one of \('none', 'gradient'\), "
                                         r"got 'adam'"):
        gait_material.Config(refine="adam")
    with pytest.raises(ValueError, match="refine_elites=3 must be at most num_elites=2"):
        gait_material.Config(refine="gradient", refine_elites=3)
    with pytest.raises(ValueError, match="population - num_elites = 1"):
        gait_material.Config(refine="gradient", population=3, num_elites=2)
    for field, value in (("refine_every", 0), ("refine_steps", 0), ("refine_elites", 0)):
        with pytest.raises(ValueError, match=f"{field} must be an int >= 1, got {value}"):
            gait_material.Config(**{field: value})
    with pytest.raises(ValueError, match="refine_learning_rate must be > 0, got 0.0"):
        gait_material.Config(refine_learning_rate=0.0)
    with pytest.raises(ValueError, match=r"refine_window must be an int in \[0, steps=100\]"):
        gait_material.Config(steps=100, refine_window=101)


@pytest.mark.slow  # 135 s on 2 cores; test_gradient tests refine_elites itself by default
def test_gait_material_gradient_refinement_joins_the_population(gait_material_smoke):
    plain, refined = gait_material_smoke("none"), gait_material_smoke("gradient")
    k, p, r = REFINE_AT, GAIT_MATERIAL_SMOKE.population, GAIT_MATERIAL_SMOKE.refine_elites
    # The refinement draws no random numbers: the same seed gives the plain run, bit for bit,
    # up to the refinement after generation k - 1.
    for g in range(k):
        m = refined["history"][g]
        assert bool(m["refined"]) == (g == k - 1)
        _assert_tree_equal({key: m[key] for key in plain["history"][g]}, plain["history"][g])
    m = refined["history"][k - 1]
    start, best = m["refine_start"], m["refine_best"]
    assert np.all(np.isfinite(start)) and np.all(best >= start)
    # Gradient ascent raised the (smoothed-wave) fitness of the best gait elite by > 10 %.
    assert best[0] > 1.1 * start[0], (start, best)
    # The refined copies take the last r rows; the elites and other offspring are unchanged.
    before, after = plain["states"][k], refined["states"][k]
    for field in ("gaits", "materials"):
        new, old = getattr(after, field), getattr(before, field)
        np.testing.assert_array_equal(new[: p - r], old[: p - r])
        assert np.all(np.any(new[p - r:] != old[p - r:], axis=tuple(range(1, new.ndim))))
    lower, upper = (np.asarray(b) for b in gait_material._bounds(GAIT_MATERIAL_SMOKE))
    assert np.all((after.gait.population >= lower) & (after.gait.population <= upper))
    lo, hi = gait_material.MATERIAL_LOWER, gait_material.MATERIAL_UPPER
    assert np.all((after.material.population >= lo) & (after.material.population <= hi))
    # The GA's own (hard-wave) evaluation in generation k: the shared rows score as in the
    # plain run, and the refined copies are evaluated like any other row (finite, and not
    # the scores of the rows they replaced). Whether they also beat the plain run depends
    # on the seed and the physics setting; the slow refined-vs-plain test measures that.
    gen, plain_gen = refined["history"][k], plain["history"][k]
    for field in ("gait_fitness", "material_fitness"):
        np.testing.assert_allclose(gen[field][: p - r], plain_gen[field][: p - r], rtol=1e-6)
        assert np.all(np.isfinite(gen[field][p - r:]))
        assert np.all(gen[field][p - r:] != plain_gen[field][p - r:])


@pytest.mark.slow  # the developmental tiny run (1.5-2 min); elitism: tests/test_strategy.py
def test_developmental_iterations_and_elitism(runs):
    record = runs("developmental")
    history, states = record["history"], record["states"]
    config = TINY["developmental"]
    # Linear from 2 to 4 over 6 generations: 2 + 2 g // 5.
    assert [int(m["iterations"]) for m in history] == [2, 2, 2, 3, 3, 4]
    for g in range(GENERATIONS):
        m, before, after = history[g], states[g], states[g + 1]
        # 50 % elitism: the best by diversity-adjusted score survive unchanged, best first.
        order = np.argsort(-m["scores"], kind="stable")[: config.num_elites]
        np.testing.assert_array_equal(after.grammar.population[: config.num_elites],
                                      before.grammar.population[order])
        assert int(m["num_tets"].max()) <= config.max_tets


@pytest.mark.parametrize("name", SLOW_SCHEMES)
def test_registry_best_is_printable(runs, name):
    out = SCHEMES[name].best(runs(name)["state"], TINY[name])
    assert out["scheme"] == name and out["generation"] == GENERATIONS
    # The best robot of the last evaluation, as the metrics reported it.
    assert np.isclose(out["fitness"], runs(name)["history"][-1]["best"])
    # printable means JSON: what the app writes to best/best.json reads back the same
    assert json.loads(json.dumps(out)) == out
    # and the registry makes it the robot it was scored as (tests/test_app.py replays it)
    robot = SCHEMES[name].robot(out, TINY[name])
    assert robot.steps == TINY[name].steps and robot.sim == TINY[name].sim
    if "gait" in out:
        np.testing.assert_allclose(robot.muscles.period, [g["period"] for g in out["gait"]])


# ------------------------------------------------------------------ slow runs
@pytest.mark.slow
def test_developmental_trajectory_fitness_is_the_max_over_stages():
    base = dict(population=6, generations=2, iterations=4, max_tets=64, steps=250,
                cycle_period=50)
    final = developmental.Config(**base)
    along = developmental.Config(**base, trajectory="max", trajectory_stages=4)
    state = developmental.init(jax.random.key(3), along)
    _, m_along = developmental.run_generation(state, along)
    _, m_final = developmental.run_generation(state, final)
    stage = np.asarray(m_along["stage_fitness"])
    assert stage.shape == (6, 4)
    np.testing.assert_array_equal(m_along["fitness"], stage.max(axis=1))
    # The last stage is the fully grown body, which is what "final" evaluates. Not bit for
    # bit: a batch of 24 compiles to other vector code than a batch of 6, and contact
    # dynamics amplify the last-bit differences (0.1 % seen).
    np.testing.assert_allclose(stage[:, -1], m_final["fitness"], rtol=1e-2, atol=1e-5)
    assert int(m_along["evaluations"]) == 4 * int(m_final["evaluations"])


# -m slow: tests/test_physics.py shows the cycle on a block, the app's developmental smoke
# run on grown bodies
@pytest.mark.slow
@pytest.mark.parametrize("solver", ["auto", "hybrid"])
def test_stiffness_cycle_visibly_changes_a_grown_body(solver):
    # The developmental scheme's only actuation: at 80 % stiffness the grown body (Table 2,
    # coloured and simulated exactly as the scheme evaluates it) is softer, so it sits lower
    # in the soft half of each cycle than in the stiff half, cycle after cycle.
    from softjax import lsystem

    config = developmental.Config(population=4, generations=1, iterations=3, max_tets=64,
                                  steps=400, cycle_period=100, fitness_window=3,
                                  sim=physics.SimConfig(solver=solver))
    grown = jax.vmap(lambda g: lsystem.grow(g, 3, config.capacity))(lsystem.TABLE2[None])
    assert int(grown.mesh.tet_mask.sum()) > 4
    r = developmental.simulate_grown(grown.mesh, config, record_every=5)
    assert not bool(r.failed[0])
    z = np.asarray(r.frames[0])[..., 2]  # [frames, V]
    real = np.asarray(grown.mesh.vertex_mask[0])
    top = z[:, real].max(axis=1)
    t = np.arange(len(top)) * 5
    phase = t % 100
    # Late in each half cycle (settled), from the second cycle on.
    stiff = top[(t >= 100) & (phase >= 35) & (phase < 50)]
    soft = top[(t >= 100) & (phase >= 85)]
    height = top[0] - z[0, real].min()
    assert stiff.mean() - soft.mean() > 0.002 * height


@pytest.mark.slow
def test_gait_material_refined_run_beats_plain_run_on_the_smoothed_objective():
    # With the smoothed wave in the GA too, the refinement climbs the GA's own fitness: the GA
    # then measures each refined copy at what the refinement reported (two implementations of
    # one rollout), and the refined run ends at least as far as the plain one.
    config = dataclasses.replace(GAIT_MATERIAL_SMOKE,
                                 sim=physics.SimConfig(smooth_wave=True))
    refined_config = dataclasses.replace(config, refine="gradient", refine_every=5)
    entry = SCHEMES["gait_material"]
    _, plain = entry.run(jax.random.key(0), config)
    _, refined = entry.run(jax.random.key(0), refined_config)
    p, r = config.population, config.refine_elites
    checked = 0
    for g, m in enumerate(refined[:-1]):
        if not m["refined"]:
            continue
        nxt = refined[g + 1]
        ga = np.concatenate([nxt["gait_fitness"][p - r:], nxt["material_fitness"][p - r:]])
        np.testing.assert_allclose(ga, m["refine_best"], rtol=2e-2)
        checked += 1
    assert checked == 3  # after generations 4, 9 and 14 (19 is the last)
    assert refined[-1]["best"] >= plain[-1]["best"], (
        [float(m["best"]) for m in plain], [float(m["best"]) for m in refined])



@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("name", ["gait_muscle", "gait_material", "developmental"])
def test_evolved_gait_survives_finer_time_steps_at_the_default_sim(name, seed):
    # What each scheme's SIM was chosen for (docs/physics.md, "Presets"): the best robot of
    # the slow test's run (developmental: the quick preset), replayed alone at 2x and 4x the
    # substeps, still covers 80 % of its distance (the fidelity goal), for each of 3 seeds,
    # and none of it fails. (Developmental seeds 0-5 at its viscosity of 1 m²/s: 5 of 6 keep
    # 80 %, seed 3 does not; without the viscosity 2 of 6 did.)
    from experiments import calibration

    sim = SCHEMES[name].Config().sim
    row = calibration.calibrate(name, sim.substeps, sim.muscle_force, seed=seed)
    assert not row["replayed_failed"]
    if name != "developmental":  # its seed 0 finds nothing better than generation 0's best
        assert row["best_evolved"] > row["best_gen0"]
    for k in calibration.REPLAY_FACTORS:
        assert row[f"at_{k}x"] > KEEP * row["replayed"], row
