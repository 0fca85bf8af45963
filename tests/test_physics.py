"""The XPBD solver against what physics says, and its fast paths against plain references."""

import dataclasses
import types
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from softjax import physics
from softjax.mesh import translate
from softjax.mesh.shapes import box
from softjax.physics import rollout as physics_rollout
from softjax.physics import solver, statics

G = 9.81
sim = jax.jit(physics.simulate, static_argnames=("num_steps", "record_every"))


def block(nx=4, ny=4, nz=4, cell=0.1, lift=0.0):
    return translate(box(nx, ny, nz, cell=cell), [0.0, 0.0, lift])


def speeds(rollout):
    return np.linalg.norm(np.asarray(rollout.velocities), axis=-1)


def test_free_fall_matches_half_g_t_squared():
    mesh = block(2, 2, 2, lift=10.0)
    steps = 60  # one second, far above the ground
    r = sim(mesh, physics.Material(), steps)
    drop = float(r.centroid[0, 2] - r.centroid[-1, 2])
    t = steps * physics.SimConfig().dt
    assert drop == pytest.approx(0.5 * G * t**2, rel=0.01)
    # a free body keeps its shape: every vertex fell by the same amount
    fell = np.asarray(mesh.vertices[:, 2] - r.positions[:, 2])
    np.testing.assert_allclose(fell, drop, rtol=1e-3)


def test_block_dropped_comes_to_rest():
    mesh = block(4, 4, 4, lift=0.1)
    r = sim(mesh, physics.Material(1.0, 1.0, 0.5, 0.5), 180)  # 3 s, default solver
    x = np.asarray(r.positions)
    assert not bool(r.failed)
    assert speeds(r).max() < 0.01  # every vertex slower than 1 cm/s
    assert x[:, 2].min() > -1e-3  # none below the ground by more than 1 mm
    sag = 1.0 - (x[:, 2].max() - x[:, 2].min()) / 0.4
    assert 0.0 < sag <= 0.03
    vol = float(physics.volume(mesh, r.positions) / physics.volume(mesh))
    assert vol == pytest.approx(1.0, abs=0.02)


def _rest_sag_and_volume(mesh, config, steps=180):
    r = sim(mesh, physics.Material(1.0, 1.0, 0.5, 1.0), steps, config=config)
    z = np.asarray(r.positions)[:, 2]
    assert not bool(r.failed) and speeds(r).max() < 0.01
    return (1.0 - (z.max() - z.min()) / 0.4,
            float(physics.volume(mesh, r.positions) / physics.volume(mesh)))


@pytest.mark.slow  # 30 s of compilation; the hybrid's own rows are tested by the overflow test
def test_hybrid_equals_gauss_seidel_when_the_colouring_is_complete():
    mesh = block(3, 3, 3, lift=0.05)  # host colouring: every row is in a table
    a = sim(mesh, physics.Material(), 60, config=physics.SimConfig(solver="gauss_seidel"))
    b = sim(mesh, physics.Material(), 60, config=physics.SimConfig(solver="hybrid"))
    np.testing.assert_allclose(np.asarray(b.positions), np.asarray(a.positions), atol=1e-6)


def test_hybrid_solves_the_rows_an_overflowed_colouring_missed():
    # Too few colours for the block (its vertices are in up to 20+ tets): the jittable
    # colouring leaves rows out. Gauss-Seidel alone would never project them; the hybrid
    # solver projects them by Jacobi and the block rests nearly as stiffly as with a full
    # colouring, stiffer than all-Jacobi at the same substeps.
    from softjax.mesh import colouring

    mesh = block(4, 4, 4)
    partial, overflow = colouring.with_colouring(mesh, num_colours=12)
    missing = int(jnp.sum(colouring.uncoloured_rows(partial.tet_colours, mesh.tet_mask)))
    assert bool(overflow) and missing > 0.2 * int(mesh.num_tets)
    sag_full, vol_full = _rest_sag_and_volume(mesh, physics.SimConfig(solver="gauss_seidel"))
    sag_hybrid, vol_hybrid = _rest_sag_and_volume(partial, physics.SimConfig(solver="hybrid"))
    # the averaged rows are softer, but the coloured majority keeps the block near its sag
    assert sag_full < sag_hybrid < 1.5 * sag_full
    assert vol_hybrid == pytest.approx(1.0, abs=0.02)
    # With a single colour almost every row is missing: Gauss-Seidel alone then holds the
    # block up by a few independent rows only and it slumps; the hybrid pass holds it.
    single, _ = colouring.with_colouring(mesh, num_colours=1)
    slump = []
    for name in ("gauss_seidel", "hybrid"):
        r = sim(single, physics.Material(1.0, 1.0, 0.5, 1.0), 120,
                config=physics.SimConfig(solver=name))
        z = np.asarray(r.positions)[:, 2]
        slump.append(1.0 - (z.max() - z.min()) / 0.4)
    assert slump[0] > 3 * slump[1]


def column(cell=0.05):
    """A 0.2 x 0.2 x 0.4 m column (a thinner one of stiffness 0.8 buckles under its own
    weight, as the continuum says it must: its critical height is 0.35 m at 0.1 m wide)."""
    n = round(0.2 / cell)
    return block(n, n, 2 * n, cell=cell)


def rest_sag(mesh, stiffness, config=physics.SimConfig(), steps=240, height=0.4):
    """Relative shortening of a body left to settle under its own weight (mean of the last
    second, so a remaining ripple averages out)."""
    r = sim(mesh, physics.Material(stiffness, stiffness, 0.8, 1.0), steps, config=config,
            record_every=6)
    frames = np.asarray(r.frames)[-10:, :, 2]
    assert not bool(r.failed)
    return float(np.mean(1.0 - (frames.max(1) - frames.min(1)) / height))


def continuum_sag(stiffness, config=physics.SimConfig(), height=0.4):
    """A free elastic column's self-weight shortening, rho g H / (2 E)."""
    return config.density * config.gravity * height / (2 * float(physics.young_modulus(
        stiffness, config)))


@pytest.mark.parametrize("stiffness", [1.0, 0.8])
def test_column_rests_where_the_static_equilibrium_is(stiffness):
    # The material is a continuum (neo-Hookean tets), not calibrated springs. At the default
    # substeps the column settles where the direct minimisation of its energy puts it
    # (statics.rest_shape, base held by friction); that equilibrium with its base free to
    # slide is the free column's rho g H / 2E; and the paper's 0.8 is markedly softer than 1.
    mesh, material = column(), physics.Material(stiffness, stiffness, 0.8, 1.0)
    sag = rest_sag(mesh, stiffness)
    stuck = 1.0 - np.ptp(statics.rest_shape(mesh, material, base="stuck")[:, 2]) / 0.4
    sliding = 1.0 - np.ptp(statics.rest_shape(mesh, material, base="sliding")[:, 2]) / 0.4
    assert sag == pytest.approx(stuck, rel=0.1)
    assert sliding == pytest.approx(continuum_sag(stiffness), rel=0.1)
    assert stuck < sliding  # the grip of the ground stiffens the base


def test_sag_does_not_depend_on_the_mesh():
    coarse = rest_sag(column(0.1), 0.8)
    fine = rest_sag(column(0.05), 0.8)
    assert fine == pytest.approx(coarse, rel=0.1)


# hybrid differs from auto only in the rows a colouring missed (none here): -m slow
@pytest.mark.parametrize("solver", ["auto", pytest.param("hybrid", marks=pytest.mark.slow)])
def test_sag_agrees_with_four_times_the_substeps(solver):
    # float64, the physics alone (float32 rests as float64 does: tests/test_precision.py).
    # "hybrid" here colours the mesh in jit (another colouring, another sweep order).
    with jax.enable_x64(True):
        mesh = column(0.1)
        mesh = dataclasses.replace(mesh, vertices=mesh.vertices.astype(jnp.float64))
        if solver == "hybrid":
            mesh = dataclasses.replace(mesh, tet_colours=None, edge_colours=None)
        base = physics.SimConfig()
        sags = [rest_sag(mesh, 1.0, dataclasses.replace(base, substeps=n))
                for n in (base.substeps, 4 * base.substeps)]
    assert sags[0] == pytest.approx(sags[1], rel=0.1)


def test_jacobi_is_refused_with_the_reason():
    with pytest.raises(ValueError, match="softer"):
        physics.SimConfig(solver="jacobi")


def test_stiffness_cycle_visibly_changes_the_shape():
    # The developmental scheme moves bodies by cycling stiffness between 1 and 0.8: the
    # sag must change by a few per cent of strain, or a grown body cannot move.
    stiff, soft = rest_sag(column(0.1), 1.0), rest_sag(column(0.1), 0.8)
    assert soft - stiff > 0.015


def test_softer_material_sags_more():
    mesh = block(2, 2, 4, lift=0.0)
    sags = []
    for s in (1.0, 0.8, 0.5):
        r = sim(mesh, physics.Material(s, s, 0.8, 0.5), 120)
        z = np.asarray(r.positions)[:, 2]
        sags.append(1.0 - (z.max() - z.min()) / 0.4)
    assert sags[0] < sags[1] < sags[2]
    # PhysX-like: 80 % stiffness is markedly softer than 100 % (see the mapping's docstring)
    assert sags[1] > 2.5 * sags[0]


@pytest.mark.parametrize("mu", [0.5, 1.0])
def test_sliding_block_stops_at_coulomb_distance(mu):
    mesh = block(2, 2, 1, lift=0.0)
    v0 = 2.0
    r = sim(mesh, physics.Material(1.0, 1.0, mu, 0.5), 90, initial_velocity=[v0, 0.0, 0.0])
    travelled = float(r.centroid[-1, 0] - r.centroid[0, 0])
    assert speeds(r).max() < 0.01  # it has stopped
    assert travelled == pytest.approx(v0**2 / (2 * mu * G), rel=0.15)


def test_momentum_is_conserved_without_gravity_and_ground():
    # Every correction is equal and opposite (mass-weighted), so the algorithm conserves
    # linear momentum exactly; float64 shows it (float32 round-off alone drifts ~2e-4).
    with jax.enable_x64(True):
        mesh = block(3, 2, 2)
        mesh = dataclasses.replace(mesh, vertices=mesh.vertices.astype(jnp.float64))
        config = physics.SimConfig(gravity=0.0, ground=False)
        v0 = jax.random.normal(jax.random.PRNGKey(0), mesh.vertices.shape, jnp.float64) * 0.5
        muscles = physics.Muscles.create([[0, len(mesh.vertices) - 1]], period=20, phase=0,
                                         duty=0.5)
        model, _ = physics.init(mesh, physics.Material(), config=config)
        mass = np.asarray(model.mass)
        r = sim(mesh, physics.Material(), 60, muscles=muscles, config=config, initial_velocity=v0)
        p0 = (mass[:, None] * np.asarray(v0)).sum(0)
        p1 = (mass[:, None] * np.asarray(r.velocities)).sum(0)
        scale = (mass * np.linalg.norm(np.asarray(v0), axis=1)).sum()
        assert np.abs(p1 - p0).max() <= 1e-4 * scale
        # and the body did deform and damp, so the test is not trivially static
        assert speeds(r).mean() < np.linalg.norm(np.asarray(v0), axis=1).mean()


def _kick(kind):
    """A 0.3 x 0.2 x 0.2 m block (float64), its masses, and an initial velocity: a rigid
    motion (translation and spin), or random per vertex (mostly deformation)."""
    mesh = block(3, 2, 2)
    mesh = dataclasses.replace(mesh, vertices=mesh.vertices.astype(jnp.float64))
    x = np.asarray(mesh.vertices)
    mass = np.asarray(physics.init(mesh, physics.Material())[0].mass)
    if kind == "rigid":
        c = (mass[:, None] * x).sum(0) / mass.sum()
        v0 = np.array([0.2, 0.1, -0.3]) + np.cross([0.3, -1.0, 2.0], x - c)
    else:
        v0 = 0.3 * np.asarray(jax.random.normal(jax.random.PRNGKey(0), x.shape, jnp.float64))
    return mesh, mass, v0


def _kinetic(mass, v):
    return 0.5 * float((mass * (np.asarray(v) ** 2).sum(1)).sum())


def test_viscosity_damps_deformation_at_a_rate_of_the_material_not_of_the_step():
    # No gravity, no ground, no frame damping: what is left of a random kick after 0.25 s.
    # Without viscosity only the solver's own numerical damping acts, and it depends on the
    # step (measured: 4.4 % of the energy left at 16 substeps, 8.9 % at 64); with a viscosity
    # of 0.5 m^2/s the material's decay dominates and the substeps agree (4.26 / 4.27 %).
    # A rigid motion has no strain rate: the viscosity leaves it alone. Momentum is kept.
    with jax.enable_x64(True):
        mat = physics.Material(1.0, 1.0, 0.8, 0.0)
        left = {}
        for kind in ("rigid", "random"):
            mesh, mass, v0 = _kick(kind)
            for nu in (0.0, 0.5):
                for n in (16, 64):
                    cfg = physics.SimConfig(gravity=0.0, ground=False, substeps=n, viscosity=nu)
                    r = sim(mesh, mat, 15, config=cfg, initial_velocity=v0)
                    p0, p1 = (mass[:, None] * v0).sum(0), (mass[:, None] * np.asarray(
                        r.velocities)).sum(0)
                    assert np.abs(p1 - p0).max() < 1e-9 * np.abs(mass[:, None] * v0).sum()
                    left[kind, nu, n] = _kinetic(mass, r.velocities) / _kinetic(mass, v0)
    for n in (16, 64):
        assert left["rigid", 0.5, n] == pytest.approx(left["rigid", 0.0, n], rel=1e-3)
        assert left["rigid", 0.5, n] > 0.99
    assert left["random", 0.5, 16] == pytest.approx(left["random", 0.5, 64], rel=0.05)
    assert left["random", 0.0, 64] > 1.5 * left["random", 0.0, 16]  # the step's own damping


def test_viscosity_does_not_move_the_rest_state():
    plain = rest_sag(column(0.1), 1.0)
    viscous = rest_sag(column(0.1), 1.0, physics.SimConfig(viscosity=0.5))
    assert viscous == pytest.approx(plain, rel=0.01)


def test_firing_muscle_pulls_its_vertices_together():
    mesh = block(4, 1, 1, cell=0.05)
    x = np.asarray(mesh.vertices)
    a = int(np.argmin(np.linalg.norm(x - [0.0, 0.0, 0.05], axis=1)))
    b = int(np.argmin(np.linalg.norm(x - [0.2, 0.0, 0.05], axis=1)))

    def gap(duty):
        m = physics.Muscles.create([[a, b]], period=1000, phase=0, duty=duty)
        config = physics.SimConfig(muscle_model="force", muscle_force=10.0)
        r = sim(mesh, physics.Material(), 30, muscles=m, config=config)
        return float(np.linalg.norm(r.positions[a] - r.positions[b]))

    assert gap(1.0) < 0.98 * gap(0.0)


def test_square_wave_semantics():
    t = jnp.arange(100.0)
    on = np.asarray(physics.square_wave(t, 20.0, 5.0, 0.25))
    assert not on[:5].any()  # delay before the first rising edge
    np.testing.assert_array_equal(np.flatnonzero(np.diff(on) > 0) + 1, [5, 25, 45, 65, 85])
    assert on[5:25].sum() == 5  # on for a quarter of each period
    smooth = np.asarray(physics.smooth_square_wave(t, 20.0, 5.0, 0.25, 0.5))
    u = np.asarray(t) % 20
    far = (np.abs(u - 5) > 2) & (np.abs(u - 10) > 2) & (np.asarray(t) > 8)  # off the edges
    np.testing.assert_allclose(smooth[far], on[far], atol=0.05)
    assert 0.3 < smooth[25] < 0.7 and 0.3 < smooth[30] < 0.7  # half-way at each edge


def test_smoothed_stiffness_cycle_follows_the_cycle_off_its_edges():
    # With `smooth_wave` the cycle's switches take a few steps instead of one: the factor
    # stays within [low, 1], equals the hard cycle away from the switches and is half-way
    # through each switch at it.
    from softjax.physics import actuation

    cycle = physics.StiffnessCycle(200.0, 0.8)
    t = jnp.arange(600.0)

    def factor(smooth):
        cfg = physics.SimConfig(smooth_wave=smooth, wave_temperature=2.0)
        model = types.SimpleNamespace(cycle=cycle, config=cfg)
        return np.asarray(jax.vmap(lambda s: actuation.stiffness_factor(model, s))(t))

    hard, smooth = factor(False), factor(True)
    u = np.asarray(t) % 100
    far = (np.minimum(u, 100 - u) > 12) & (np.asarray(t) > 20)
    np.testing.assert_allclose(smooth[far], hard[far], atol=2e-3)
    assert smooth.min() >= 0.8 - 1e-6 and smooth.max() <= 1.0 + 1e-6
    assert np.all(np.abs(np.diff(smooth)) < 0.05)  # no jump: at most 1/4 of the swing a step
    for edge in (300, 400):
        assert 0.85 < smooth[edge] < 0.95


def _materials():
    return physics.Material(
        volume_stiffness=jnp.array([1.0, 0.5, 0.8, 0.3]),
        stretching_stiffness=jnp.array([1.0, 0.6, 0.9, 0.4]),
        friction=jnp.array([0.5, 1.0, 0.7, 0.6]),
        damping=jnp.array([0.0, 0.2, 0.5, 1.0]),
    )


def test_vmap_equals_separate_calls_and_population_path():
    mesh = block(2, 2, 2, lift=0.05)
    mats = _materials()
    batched = jax.jit(jax.vmap(lambda m: physics.simulate(mesh, m, 40)))(mats)
    population = jax.jit(lambda m: physics.simulate_population(mesh, m, 40))(mats)
    for i in range(4):
        one = sim(mesh, jax.tree.map(lambda a, i=i: a[i], mats), 40)
        np.testing.assert_allclose(batched.positions[i], one.positions, atol=1e-5)
        np.testing.assert_allclose(population.positions[i], one.positions, atol=1e-5)
        np.testing.assert_allclose(population.centroid[i], one.centroid, atol=1e-5)
    # the materials differ, so the runs do too (the comparison above is not vacuous)
    assert float(jnp.abs(population.positions[0] - population.positions[3]).max()) > 1e-3


def _shapes_in(jaxpr) -> set:
    """The shapes of every value a jaxpr computes, its sub-jaxprs included."""
    shapes = set()
    for eqn in jaxpr.eqns:
        shapes |= {tuple(v.aval.shape) for v in eqn.outvars}
        for param in eqn.params.values():
            for sub in param if isinstance(param, tuple | list) else (param,):
                inner = getattr(sub, "jaxpr", sub)
                if hasattr(inner, "eqns"):
                    shapes |= _shapes_in(inner)
    return shapes


def test_vmapped_simulate_takes_the_population_layout_and_keeps_its_gradient():
    """`jax.vmap(physics.simulate)` is the population-innermost path (its batching rule), with
    the numbers of separate calls; shared and per-body leaves mix freely, and different
    meshes fall back to JAX's own batching. (Its gradient: the slow test below.)"""
    mesh = block(2, 2, 2, lift=0.05)
    mats = _materials()
    top = int(np.argmax(np.asarray(mesh.vertices)[:, 2]))
    muscles = physics.Muscles.create([[0, top]], period=24, phase=0, duty=0.5)
    periods = jnp.array([[16.0], [20.0], [28.0], [36.0]])  # per body; pairs shared
    v0 = jnp.zeros((4, 3)).at[:, 0].set(jnp.array([0.0, 0.1, 0.2, 0.3]))

    def run(m, period, v):
        mus = dataclasses.replace(muscles, period=period)
        return physics.simulate(mesh, m, 30, muscles=mus, initial_velocity=v)

    batched = jax.jit(jax.vmap(run))(mats, periods, v0)
    # the layout: positions of all bodies innermost, [V, 3, P], appear in the computation
    shapes = _shapes_in(jax.make_jaxpr(jax.vmap(run))(mats, periods, v0).jaxpr)
    assert (mesh.vertices.shape[0], 3, 4) in shapes
    # Float rounding differs between a batch and one body, and the sliding contact of a
    # firing muscle amplifies it to 1.4e-5 m in 30 frames (JAX's own batching of the plain
    # code differs from one body by as much, and from the rule's batch by 3e-7 m).
    single = jax.jit(run)
    for i in range(4):
        one = single(jax.tree.map(lambda a, i=i: a[i], mats), periods[i], v0[i])
        np.testing.assert_allclose(batched.positions[i], one.positions, atol=5e-5)
    assert float(jnp.abs(batched.positions[0] - batched.positions[3]).max()) > 1e-3

    # different meshes: JAX's batching of the plain code, the same numbers as one by one
    other = translate(mesh, [0.3, 0.0, 0.0])
    meshes = jax.tree.map(lambda a, b: jnp.stack([a, b]), mesh, other)
    two = jax.jit(jax.vmap(lambda m, mat: physics.simulate(m, mat, 20)))(
        meshes, jax.tree.map(lambda a: a[:2], mats))
    for i, m in enumerate((mesh, other)):
        one = sim(m, jax.tree.map(lambda a, i=i: a[i], mats), 20)
        np.testing.assert_allclose(two.centroid[i], one.centroid, atol=1e-5)


@pytest.mark.slow  # 130 s of compiling gradients; the unbatched gradient through the same
# derivative is checked against finite differences by default (smooth phase, below)
def test_gradient_of_a_vmapped_simulate_is_that_of_separate_calls():
    mesh = block(2, 2, 2, lift=0.05)
    mats = _materials()

    def height(stiffness, vmapped):
        m = dataclasses.replace(mats, volume_stiffness=stiffness)
        if vmapped:
            return jax.vmap(lambda mm: physics.simulate(mesh, mm, 20).centroid[-1, 2])(m).sum()
        return sum(physics.simulate(mesh, jax.tree.map(lambda a, i=i: a[i], m), 20)
                   .centroid[-1, 2] for i in range(4))

    s = jnp.array([0.9, 0.6, 0.8, 0.4])
    grad = jax.jit(jax.grad(height), static_argnums=1)
    g_batched = grad(s, True)
    np.testing.assert_allclose(g_batched, grad(s, False), rtol=2e-3, atol=1e-9)
    assert np.all(np.abs(np.asarray(g_batched)) > 0)


def test_stride_order_is_a_permutation_that_separates_an_edges_neighbours():
    for n in (0, 1, 2, 7, 128, 1992):
        np.testing.assert_array_equal(np.sort(np.asarray(solver.spread_rows(n))),
                                      np.arange(n))
    first = np.asarray(block(16, 4, 4).edges)[:, 0]
    order = np.asarray(solver.spread_rows(first.size))
    # stored sorted by the first vertex, consecutive edges mostly share it; in the stride
    # order (what the full passes scatter in) they never do here
    assert np.mean(first[1:] == first[:-1]) > 0.5
    assert not np.any(first[order][1:] == first[order][:-1])


def test_population_in_batches_equals_one_batch():
    """A population run in batches (padded with copies of body 0 to whole batches) gives each
    body what one batch of all of them gives: per-body materials, muscles and initial
    velocities, and a shared one, with 11 bodies in batches of 4."""
    mesh = block(2, 2, 2, lift=0.05)
    n = 11
    values = jnp.linspace(0.0, 1.0, n)
    mats = physics.Material(volume_stiffness=0.3 + 0.7 * values, stretching_stiffness=1.0,
                            friction=1.0 - 0.5 * values, damping=values)
    top = int(np.argmax(np.asarray(mesh.vertices)[:, 2]))
    each = [physics.Muscles.create([[0, top]], period=20 + 4 * i, phase=0, duty=0.5)
            for i in range(n)]
    muscles = jax.tree.map(lambda *a: jnp.stack(a), *each)
    v0 = jnp.zeros((n, 3)).at[:, 0].set(values)
    run = jax.jit(lambda b: physics.simulate_population(
        mesh, mats, 40, muscles=muscles, initial_velocity=v0, record_every=10,
        config=physics.SimConfig(muscle_model="force", muscle_force=3.0), batch_size=b),
        static_argnums=0)
    whole, batched = run(n), run(4)
    for name in ("centroid", "positions", "velocities", "frames"):
        a, b = getattr(whole, name), getattr(batched, name)
        assert a.shape == b.shape and a.shape[0] == n
        # float rounding differs with the batch width; friction's thresholds amplify it
        np.testing.assert_allclose(b, a, atol=1e-4 if name != "velocities" else 5e-3)
    np.testing.assert_array_equal(batched.failed, whole.failed)
    # the bodies differ, so a mix-up of batches would show
    assert float(jnp.abs(whole.centroid[0, -1] - whole.centroid[-1, -1]).max()) > 1e-2


def test_automatic_batches_keep_the_state_within_budget():
    mesh = block(16, 4, 4)
    per_body = 3 * mesh.vertices.shape[0] * 3 * 4
    assert physics_rollout.population_batch(mesh, 40) == 40  # the standard scene runs as one batch
    assert physics_rollout.population_batch(mesh, 12) == 16  # padded to whole vectors
    assert physics_rollout.population_batch(mesh, 8) == 16  # one vector pads to two
    assert physics_rollout.population_batch(mesh, 20) == 24
    big = block(16, 10, 10)  # room for fewer than 16 bodies: a batch stays within budget
    big_body = 3 * big.vertices.shape[0] * 3 * 4
    assert 8 * big_body <= physics_rollout.BATCH_STATE_BYTES < 16 * big_body
    assert physics_rollout.population_batch(big, 8) == 8
    assert physics_rollout.population_batch(mesh, 5) == 5  # not below one vector
    for n in (160, 640, 1000):
        b = physics_rollout.population_batch(mesh, n)
        assert b % 8 == 0 and b * per_body <= physics_rollout.BATCH_STATE_BYTES
        assert -(-n // b) * b - n < 8 * -(-n // b)  # padding below 8 bodies per batch
    with pytest.raises(ValueError, match="batch_size must be a positive int"):
        physics.simulate_population(mesh, physics.Material(), 1, num_bodies=2, batch_size=0)


def test_inverted_tet_fails_its_body_only_when_asked():
    """A vertex kicked through the opposite face at 20 m/s turns a tet inside out for a
    while. By default that passes (the body recovers); with `fail_on_inversion` the body is
    flagged at the first frame with an inverted tet and frozen at its last good state,
    while an unkicked body in the same batch carries on."""
    mesh = box(2, 1, 1, cell=0.1)
    x = np.asarray(mesh.vertices)
    tets = np.asarray(mesh.tets)
    top = int(np.argmin(np.abs(x - [0.1, 0.0, 0.1]).sum(1)))
    kick = np.zeros((2,) + x.shape, np.float32)
    kick[0, top] = [0.0, 0.0, -20.0]
    soft = physics.Material(0.1, 0.3, 0.5, 0.0)
    min_volume = lambda frames: min(np.linalg.det(f[tets][:, 1:] - f[tets][:, :1]).min()
                                    for f in np.asarray(frames))

    def run(flag):
        cfg = physics.SimConfig(fail_on_inversion=flag, ground=False, gravity=0.0)
        return physics.simulate_population(mesh, soft, 30, config=cfg, initial_velocity=kick,
                                           record_every=1, num_bodies=2)

    off, on = run(False), run(True)
    assert min_volume(off.frames[0]) < 0 and not bool(off.failed[0])
    np.testing.assert_array_equal(on.failed, [True, False])
    assert min_volume(on.frames[0]) > 0  # frozen before the inversion
    np.testing.assert_allclose(on.positions[1], off.positions[1], atol=1e-6)


def test_same_inputs_give_bitwise_equal_results():
    mesh = block(2, 2, 2, lift=0.05)
    a = sim(mesh, physics.Material(), 30)
    b = sim(mesh, physics.Material(), 30)
    assert np.array_equal(np.asarray(a.positions), np.asarray(b.positions))
    assert np.array_equal(np.asarray(a.centroid), np.asarray(b.centroid))


def test_absurd_member_is_flagged_and_others_unchanged():
    mesh = block(2, 2, 2, lift=0.05)
    values = _materials().as_array()
    # Material refuses out-of-range values on the host, but traced values are not checked:
    # an anti-damped member (damping -1e4) explodes.
    run = jax.jit(lambda v: physics.simulate_population(mesh, physics.Material.from_array(v), 40))
    good, mixed = run(values), run(values.at[2, 3].set(-1e4))
    np.testing.assert_array_equal(np.asarray(mixed.failed), [False, False, True, False])
    assert np.all(np.isfinite(np.asarray(mixed.positions)))  # frozen, not NaN
    keep = np.array([0, 1, 3])
    assert np.array_equal(np.asarray(mixed.positions)[keep], np.asarray(good.positions)[keep])


def _different_bodies():
    """Three differently shaped bodies padded to one shape and stacked (as grown ones are)."""
    from softjax.mesh import pad, place_on_ground, stack

    bodies = [place_on_ground(box(*n, cell=0.1), 0.02) for n in ((3, 2, 2), (2, 2, 2),
                                                                 (1, 1, 3))]
    cap = lambda f: max(getattr(b, f).shape[0] for b in bodies)
    colours = tuple(tuple(max(getattr(b, t).shape[i] for b in bodies) for i in (0, 1))
                    for t in ("edge_colours", "tet_colours"))
    return stack([pad(b, cap("vertices"), cap("tets"), cap("edges"), cap("faces"), cap("ties"),
                      colour_shapes=colours) for b in bodies])


@pytest.mark.slow  # the coloured twin of the next test, which the developmental scheme runs
def test_different_bodies_as_one_disjoint_mesh_equal_vmap():
    meshes = _different_bodies()
    cycle = physics.StiffnessCycle(period=40.0, low=0.8)
    mat = physics.Material(0.9, 0.9, 0.6, 0.5)
    fast = jax.jit(lambda m: physics.simulate_bodies(m, mat, 90, stiffness_cycle=cycle,
                                                     record_every=30))(meshes)
    plain = jax.jit(jax.vmap(lambda m: physics.simulate(m, mat, 90, stiffness_cycle=cycle,
                                                        record_every=30)))(meshes)
    assert fast.centroid.shape == plain.centroid.shape == (3, 91, 3)
    assert np.ptp(np.asarray(fast.centroid[:, -1, 2])) > 0.01  # the bodies differ
    np.testing.assert_allclose(fast.centroid, plain.centroid, atol=2e-6)
    np.testing.assert_allclose(fast.positions, plain.positions, atol=1e-5)
    np.testing.assert_allclose(fast.frames, plain.frames, atol=1e-5)
    assert not np.any(np.asarray(fast.failed))


def test_uncoloured_bodies_resolve_their_solver_as_one_body_does():
    # Grown bodies come without a colouring: the batch path colours each body and runs the
    # hybrid solver, exactly as `simulate` does for one of them.
    meshes = dataclasses.replace(_different_bodies(), edge_colours=None, tet_colours=None)
    mat = physics.Material(0.9, 0.9, 0.6, 0.5)
    fast = jax.jit(lambda m: physics.simulate_bodies(m, mat, 60))(meshes)
    plain = jax.jit(jax.vmap(lambda m: physics.simulate(m, mat, 60)))(meshes)
    np.testing.assert_allclose(fast.centroid, plain.centroid, atol=2e-6)
    # the union's jit colouring leaves its last colours empty for every body: the union skips
    # them (`solver.gauss_seidel`), one body alone under vmap cannot; the same numbers, and
    # the same derivative through the skipped passes
    coloured = jax.vmap(physics.model.colour)(meshes)
    table = np.asarray(coloured.tet_colours)
    assert not np.any(table[:, -1] >= 0) and np.any(table[:, 0] >= 0)
    for b in range(table.shape[0]):  # complete: every real tet in one colour
        rows = np.sort(table[b][table[b] >= 0])
        np.testing.assert_array_equal(rows, np.flatnonzero(np.asarray(meshes.tet_mask[b])))
    # The derivative in float64 (the two paths agree to 1e-7 of it there; float32's rounding
    # is checked against float64 in tests/test_precision.py and test_gradient.py), on the
    # bodies coloured as above once, outside the gradients (an integer colouring has no
    # derivative; inside, each gradient's program compiles it again, some 10 s each)
    lift = lambda run: lambda s: jnp.sum(run(physics.Material(s, s, 0.6, 0.5)).centroid[:, -1, 2])
    with jax.enable_x64(True):
        m64 = dataclasses.replace(coloured, vertices=coloured.vertices.astype(jnp.float64))
        grad_fast = jax.jit(jax.grad(lift(lambda m: physics.simulate_bodies(m64, m, 8))))(0.9)
        grad_plain = jax.jit(jax.grad(lift(lambda m: jax.vmap(
            lambda b: physics.simulate(b, m, 8))(m64))))(0.9)
    assert abs(float(grad_plain)) > 1e-3  # landing, the stiffness moves the bodies
    np.testing.assert_allclose(grad_fast, grad_plain, rtol=1e-7)
    assert physics.model.resolved_config(physics.SimConfig(), False).solver == "hybrid"
    with pytest.raises(ValueError, match="tet_colours"):
        physics.simulate_bodies(meshes, mat, 1, config=physics.SimConfig(solver="gauss_seidel"))


def test_a_failing_body_of_a_disjoint_mesh_fails_alone():
    meshes = _different_bodies()
    # Body 1 starts 2 km away: beyond the solver's sanity bound, it fails at once.
    far = meshes.vertices.at[1].add(jnp.array([2000.0, 0.0, 0.0]))
    mat = physics.Material()
    run = jax.jit(lambda m: physics.simulate_bodies(m, mat, 30))
    good = run(meshes)
    mixed = run(dataclasses.replace(meshes, vertices=far))
    np.testing.assert_array_equal(np.asarray(mixed.failed), [False, True, False])
    keep = np.array([0, 2])
    np.testing.assert_array_equal(np.asarray(mixed.centroid)[keep],
                                  np.asarray(good.centroid)[keep])


def test_packed_bodies_are_one_mesh_of_their_real_rows():
    # Packing keeps only the real rows, body after body: the rollout is the one of that
    # packed mesh simulated as a single body (same colouring, so the same arithmetic), cut
    # back into bodies; each body's centroid is its own. Undamped, so that damping (per
    # body when packed, of the whole mesh when simulated as one) changes only rounding
    # (equal after one step; 2e-7 m after 5, growing through the contacts to 8e-6 at 40).
    meshes = dataclasses.replace(_different_bodies(), edge_colours=None, tet_colours=None)
    mat = physics.Material(0.9, 0.9, 0.6, 0.0)
    tets, verts = physics.packed_size(meshes)
    assert (tets, verts) == (int(meshes.tet_mask.sum()), int(meshes.vertex_mask.sum()))
    assert tets < meshes.tet_mask.size  # the batch is padded: packing drops rows
    packed, vertex_body, tet_body, slot, fits = physics.pack_bodies(meshes, tets + 5, verts + 3)
    assert bool(jnp.all(fits))
    assert int(packed.tet_mask.sum()) == tets and int(packed.vertex_mask.sum()) == verts
    np.testing.assert_allclose(float(physics.volume(packed)),
                               sum(float(physics.volume(jax.tree.map(lambda a: a[b], meshes)))
                                   for b in range(3)), rtol=1e-6)
    assert list(np.bincount(np.asarray(tet_body), minlength=4)) == (
        list(np.asarray(meshes.tet_mask.sum(1))) + [5])
    run = jax.jit(lambda m: physics.simulate_bodies(m, mat, 5, max_tets=tets + 5,
                                                    max_vertices=verts + 3, record_every=1))
    out = run(meshes)
    alone = jax.jit(lambda m: physics.simulate(m, mat, 5))(packed)
    x = np.asarray(alone.positions)
    s, real = np.asarray(slot), np.asarray(meshes.vertex_mask)
    for b in range(3):
        np.testing.assert_allclose(np.asarray(out.positions[b])[real[b]], x[s[b][real[b]]],
                                   atol=1e-6)
        mass = np.asarray(physics.init(packed, mat)[0].mass)[s[b][real[b]]]
        np.testing.assert_allclose(np.asarray(out.centroid[b, -1]),
                                   mass @ x[s[b][real[b]]] / mass.sum(), atol=1e-6)
    np.testing.assert_allclose(np.asarray(out.frames[:, -1]), np.asarray(out.positions))
    # padded vertex slots come back where they started
    np.testing.assert_array_equal(np.asarray(out.positions)[~real],
                                  np.asarray(meshes.vertices)[~real])


def test_packed_bodies_agree_with_each_body_alone_and_the_budget_is_enforced():
    meshes = dataclasses.replace(_different_bodies(), edge_colours=None, tet_colours=None)
    mat = physics.Material(0.9, 0.9, 0.6, 0.5)
    tets, verts = physics.packed_size(meshes)
    pack = jax.jit(lambda m, t: physics.simulate_bodies(m, mat, 60, max_tets=t,
                                                        max_vertices=verts), static_argnums=1)
    out = pack(meshes, tets)
    plain = jax.jit(jax.vmap(lambda m: physics.simulate(m, mat, 60)))(meshes)
    # the packed mesh is coloured as a whole, so the sweep visits rows in another order
    # than each body coloured alone: the same physics to the solver's order dependence
    np.testing.assert_allclose(out.centroid, plain.centroid, atol=1e-4)
    assert not np.any(np.asarray(out.failed))
    # one tet short: the last body is left out and comes back failed, the others run
    short = pack(meshes, tets - 1)
    np.testing.assert_array_equal(np.asarray(short.failed), [False, False, True])
    np.testing.assert_allclose(short.centroid[:2], plain.centroid[:2], atol=1e-4)
    with pytest.raises(ValueError, match=f"{tets} real tets.*max_tets={tets - 1}"):
        physics.simulate_bodies(meshes, mat, 1, max_tets=tets - 1, max_vertices=verts)
    with pytest.raises(ValueError, match="both max_tets and max_vertices"):
        physics.simulate_bodies(meshes, mat, 1, max_tets=tets)
    with pytest.raises(ValueError, match="gauss_seidel"):
        physics.simulate_bodies(meshes, mat, 1, max_tets=tets, max_vertices=verts,
                                config=physics.SimConfig(solver="gauss_seidel"))
    with pytest.raises(ValueError, match="max_vertices must be a static int"):
        physics.pack_bodies(meshes, tets, 2.5)


@pytest.mark.slow  # tests/test_gradient.py checks every gait parameter, phase included
def test_gradient_wrt_smooth_phase_matches_finite_differences():
    with jax.enable_x64(True):
        _check_phase_gradient()


def _check_phase_gradient():
    mesh = block(3, 2, 1, cell=0.05)
    mesh = dataclasses.replace(mesh, vertices=mesh.vertices.astype(jnp.float64))
    x = np.asarray(mesh.vertices)
    a = int(np.argmin(np.linalg.norm(x - [0.0, 0.0, 0.05], axis=1)))
    b = int(np.argmin(np.linalg.norm(x - [0.15, 0.1, 0.05], axis=1)))
    config = physics.SimConfig(smooth_wave=True, muscle_model="force", muscle_force=3.0)

    def displacement(phase):
        m = physics.Muscles(jnp.array([[a, b]]), jnp.array([40.0], jnp.float64), phase[None],
                            jnp.array([0.5], jnp.float64), jnp.array([True]))
        r = physics.simulate(mesh, physics.Material(1.0, 1.0, 0.8, 0.1), 200, muscles=m,
                             config=config)
        return r.centroid[-1, 0] - r.centroid[0, 0]

    f = jax.jit(displacement)
    grad = jax.jit(jax.grad(displacement))
    for phase in (5.0, 13.0):
        p = jnp.float64(phase)
        # the contact makes it wiggly: small steps (FD at 2e-2, 2e-3, 2e-4 converges on the
        # gradient: 6.6e-7, 8.5e-7, 9.07e-7 against 9.07e-7 at phase 5)
        fd = (f(p + 2e-4) - f(p - 2e-4)) / 4e-4
        assert abs(float(fd)) > 0  # the phase matters
        assert float(grad(p)) == pytest.approx(float(fd), rel=0.05)


def test_bad_input_raises_naming_the_argument():
    mesh = block(1, 1, 1)
    with pytest.raises(ValueError, match="friction"):
        physics.Material(1.0, 1.0, 2.0, 0.0)
    with pytest.raises(ValueError, match="volume_stiffness"):
        physics.Material(0.0, 1.0, 0.5, 0.0)
    with pytest.raises(ValueError, match="pairs"):
        bad = physics.Muscles.create([[0, 99]], 10, 0, 0.5)
        physics.simulate(mesh, physics.Material(), 5, muscles=bad)
    with pytest.raises(ValueError, match="duty"):
        physics.Muscles.create([[0, 1]], 10, 0, 1.5)
    with pytest.raises(ValueError, match="num_steps"):
        physics.simulate(mesh, physics.Material(), -1)
    with pytest.raises(ValueError, match="substeps"):
        physics.SimConfig(substeps=0)
    with pytest.raises(ValueError, match="viscosity must be >= 0"):
        physics.SimConfig(viscosity=-0.1)
    with pytest.raises(ValueError, match="viscosity is static"):
        physics.SimConfig(viscosity=jnp.float32(0.1))
    with pytest.raises(ValueError, match="solver"):
        physics.SimConfig(solver="newton")
    with pytest.raises(ValueError, match="initial_velocity"):
        physics.simulate(mesh, physics.Material(), 5, initial_velocity=np.zeros((2, 2)))
    uncoloured = dataclasses.replace(mesh, edge_colours=None, tet_colours=None)
    with pytest.raises(ValueError, match="tet_colours"):
        physics.simulate(uncoloured, physics.Material(), 5,
                         config=physics.SimConfig(solver="gauss_seidel"))


def test_caterpillar_gait_is_converged_in_the_time_step():
    """A flank wave at the gait schemes' setting (contractile muscles, 32 substeps, viscous)
    covers the same distance at twice the substeps (within 15 % + 2 mm), with no tet turned
    inside out, and without muscles the body does not creep."""
    from softjax.coevo import gait_material
    from softjax.mesh import caterpillar, gait_material_muscles

    body = caterpillar("low")
    pairs = gait_material_muscles(body)  # left 0..3 front to back, then right 0..3
    segment = np.array([0, 1, 2, 3, 0, 1, 2, 3])
    gait = physics.Muscles.create(pairs, period=40.0, phase=(-segment % 4) * 10.0, duty=0.5)
    material = physics.Material(1.0, 1.0, 0.8, 0.1)
    cfg = gait_material.SIM
    runs = [sim(body, material, 300, muscles=gait, config=dataclasses.replace(cfg, substeps=n),
                record_every=10) for n in (cfg.substeps, 2 * cfg.substeps)]
    moved = [float(r.centroid[-1, 0] - r.centroid[0, 0]) for r in runs]
    assert abs(moved[0]) > 0.01
    assert abs(moved[0] - moved[1]) <= 0.15 * abs(moved[1]) + 0.002, moved
    tets = np.asarray(body.tets)
    for r in runs:
        p = np.asarray(r.frames)[:, tets]
        assert np.linalg.det(p[:, :, 1:] - p[:, :, :1]).min() > 0 and not bool(r.failed)
    still = sim(body, material, 300, config=cfg)
    assert abs(float(still.centroid[-1, 0] - still.centroid[0, 0])) < 0.001


def ventral_wave(body, force=2.0, period=30.0, duty=0.5):
    """Eight muscles along the caterpillar's belly (z = 0), four a side, each two cells long,
    fired as a wave from tail to head (`period` steps, each on for `duty` of it, the next
    segment forward a quarter period later): `(muscles, config)`."""
    from softjax.coevo import gait_material
    from softjax.mesh import caterpillar_ventral_muscles

    segment = np.array([0, 1, 2, 3, 0, 1, 2, 3])  # front to back, a side
    muscles = physics.Muscles.create(caterpillar_ventral_muscles(body), period=period,
                                     phase=(-segment % 4) * period / 4, duty=duty)
    return muscles, dataclasses.replace(gait_material.SIM, muscle_model="force",
                                        muscle_force=force, muscle_radius=0.02)


def test_a_ventral_wave_crawls_and_is_converged():
    # Muscles that move a body are a feature: a travelling wave along the belly of muscles
    # switched instantly (`smooth_wave=False`, as PhysX switches them) crawls the caterpillar
    # forward by more than 1 cm in 10 s, the same distance (within 15 % + 2 mm, the fidelity
    # goal) at twice the substeps. It takes a viscous material: without one the ringing of
    # the muscles' vertices makes the distance wander with the step (2 N: 1.3 / 1.6 / 0.8 /
    # 1.5 cm at 32 / 64 / 96 / 128). Measured (float64, 4 N, viscosity 0.5): 8.88 / 8.42 /
    # 8.17 cm at 32 / 64 / 128 substeps (BENCHMARKS.md, "Fidelity"). With the gait schemes'
    # smoothed edges the same wave moves about 1 mm: it crawls by the kicks of the switches.
    from softjax.mesh import caterpillar

    body = caterpillar("low")
    muscles, cfg = ventral_wave(body, force=4.0)
    cfg = dataclasses.replace(cfg, viscosity=0.5, smooth_wave=False)
    material = physics.Material(1.0, 1.0, 0.8, 0.1)
    runs = [sim(body, material, 600, muscles=muscles, config=dataclasses.replace(cfg, substeps=n))
            for n in (cfg.substeps, 2 * cfg.substeps)]
    moved = [float(r.centroid[-1, 0] - r.centroid[0, 0]) for r in runs]
    assert moved[0] > 0.01
    assert abs(moved[0] - moved[1]) <= 0.15 * abs(moved[1]) + 0.002, moved


def _readme_example() -> dict:
    """Run the README's Python block ("A caterpillar in Python") as written; its names."""
    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    section = text[text.index("## A caterpillar in Python"):]
    block = section[section.index("```python\n") + 10:]
    names: dict = {}
    exec(compile(block[:block.index("```")], "README.md", "exec"), names)  # noqa: S102
    return names


def test_the_readme_caterpillar_crawls_and_is_converged():
    # The README's block, run as written: at the gait preset (contractile muscles, float32)
    # the stiff caterpillar crawls at least a quarter of its length in 10 s, and the same
    # robot in float64 at 4x the substeps travels alike (within 15 % + 2 mm), with no body
    # failing (BENCHMARKS.md, "Locomotion", has the wave on three meshes).
    readme = _readme_example()
    body, gait, rollout = readme["body"], readme["gait"], readme["rollout"]
    length = float(np.ptp(np.asarray(body.vertices)[:, 0]))
    moved = float(rollout.centroid[-1, 0] - rollout.centroid[0, 0])
    assert abs(moved) >= 0.25 * length and not bool(rollout.failed)
    cfg = physics.presets.GAIT
    with jax.enable_x64(True):
        as64 = lambda t: jax.tree.map(lambda a: a.astype(jnp.float64) if jnp.issubdtype(
            a.dtype, jnp.floating) else a, t)
        finer = sim(as64(body), physics.Material.best_guess(), 600, muscles=as64(gait),
                    config=dataclasses.replace(cfg, substeps=4 * cfg.substeps))
        fine = float(finer.centroid[-1, 0] - finer.centroid[0, 0])
    assert not bool(finer.failed)
    assert abs(moved - fine) <= 0.15 * abs(fine) + 0.002, (moved, fine)


def _pulled_block(cell, radius, frames=60):
    """A 0.3 x 0.1 x 0.1 m block of `cell` cubes, soft, weightless and off the ground, with
    one muscle pulling (always on, 1 N) between the top-surface points x = 0.05 and 0.25 m:
    the shortening of the distance between the two attachment vertices at rest, mm."""
    from softjax.mesh import box
    from softjax.mesh.muscles import nearest_vertex

    n = round(0.1 / cell)
    body = box(3 * n, n, n, cell)
    pair = nearest_vertex(body, np.array([[0.05, 0.05, 0.1], [0.25, 0.05, 0.1]]))
    muscles = physics.Muscles.create(pair[None], period=1e6, phase=0.0, duty=1.0)
    cfg = physics.SimConfig(gravity=0.0, ground=False, muscle_model="force", muscle_force=1.0,
                            muscle_radius=radius)
    out = sim(body, physics.Material(0.3, 0.3, 0.8, 1.0), frames, muscles=muscles, config=cfg)
    rest, x = np.asarray(body.vertices)[pair], np.asarray(out.positions)[pair]
    return 1000 * (np.linalg.norm(rest[1] - rest[0]) - np.linalg.norm(x[1] - x[0]))


def test_a_muscle_pulling_on_a_patch_is_mesh_convergent_and_a_point_pull_is_not():
    # A point force's local deformation grows without bound as the mesh refines (3-D
    # elasticity has no finite displacement under a point load), so a muscle on two vertices
    # shortens its span more on every finer mesh; spread over a patch of fixed radius
    # (`SimConfig.muscle_radius`) it converges. Measured (float64, 120 frames): point 9.0 /
    # 14.3 / 23.2 mm at cells of 5 / 2.5 / 1.25 cm, a 6 cm patch 8.6 / 7.41 / 7.45 mm.
    point = [_pulled_block(cell, 0.0) for cell in (0.025, 0.0125)]
    patch = [_pulled_block(cell, 0.06) for cell in (0.025, 0.0125)]
    assert point[1] > 1.4 * point[0], point
    assert patch[1] == pytest.approx(patch[0], rel=0.05), patch
    assert 0.5 * point[0] < patch[0] < point[0], (patch, point)


def test_a_patch_smaller_than_the_mesh_spacing_is_the_point_muscle_and_keeps_momentum():
    from softjax.mesh import caterpillar, caterpillar_ventral_muscles
    from softjax.physics import actuation
    from softjax.physics import model as physics_model

    body = caterpillar("low")  # 2.35 cm cells
    muscles = physics.Muscles.create(caterpillar_ventral_muscles(body), period=30.0,
                                     phase=np.arange(8.0), duty=0.5)
    x = None
    accel = {}
    for radius in (0.0, 0.01, 0.05):
        model, state = physics_model.init(
            body, physics.Material(), muscles,
            config=physics.SimConfig(muscle_model="force", muscle_radius=radius))
        x = state.positions + 0.003 * jnp.sin(jnp.arange(state.positions.size)).reshape(
            state.positions.shape)  # a deformed pose, so the pull's lines are not the rest's
        accel[radius] = np.asarray(actuation.muscle_accelerations(model, x, 3.0))
        force = accel[radius] * np.asarray(model.mass)[:, None, None]
        np.testing.assert_allclose(force.sum(0), 0.0, atol=1e-5)  # equal and opposite
    np.testing.assert_allclose(accel[0.01], accel[0.0], rtol=1e-4, atol=1e-5)
    # a 5 cm patch spreads the pull: more vertices move, the end vertex is pulled less
    moving = {r: int(np.sum(np.abs(a).sum(1) > 0)) for r, a in accel.items()}
    assert moving[0.05] > 2 * moving[0.0], moving
    assert np.abs(accel[0.05]).max() < 0.5 * np.abs(accel[0.0]).max()
