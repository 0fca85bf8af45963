"""Contractile muscles (`SimConfig.muscle_model="contract"`): the active strain's algebra,
physics that it must keep (volume, momentum, a contraction that settles where the material
puts it), bounded strength, gradients against finite differences and the batched path against
single rollouts."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from softjax import gait as gaitlib
from softjax import physics
from softjax.mesh import caterpillar, gait_material_muscles, translate
from softjax.mesh.shapes import box
from softjax.physics import actuation, constraints, presets

sim = jax.jit(physics.simulate, static_argnames=("num_steps", "record_every"))
FREE = physics.SimConfig(gravity=0.0, ground=False)


def as_f64(tree):
    return jax.tree.map(lambda a: a.astype(jnp.float64) if jnp.issubdtype(a.dtype, jnp.floating)
                        else a, tree)


def bar(nx=6, cell=0.05):
    return translate(box(nx, 2, 2, cell=cell), [0.0, 0.0, 0.2])


def end_vertices(mesh):
    x = np.asarray(mesh.vertices)
    mid = x.mean(0)
    a = int(np.argmin(np.linalg.norm(x - [x[:, 0].min(), mid[1], mid[2]], axis=1)))
    b = int(np.argmin(np.linalg.norm(x - [x[:, 0].max(), mid[1], mid[2]], axis=1)))
    return a, b


def model_of(mesh, muscles, config):
    return physics.init(mesh, physics.Material(), muscles, None, config)[0]


def test_active_rest_is_the_tet_contracted_along_its_muscle():
    # Every tet fully under one firing muscle along a direction m: its active rest edges are
    # its rest edges contracted by 1 - c along m and widened by (1 - c)^(-1/2) across, that
    # shape has both constraints at zero, and the passive rest shape loads the isochoric one
    # only (the active strain keeps the volume).
    with jax.enable_x64(True):
        mesh = as_f64(box(1, 1, 1, cell=0.1))
        x = np.asarray(mesh.vertices)
        pairs = np.array([[0, int(np.argmax(x.sum(1)))]])
        m = physics.Muscles.create(pairs, period=10.0, phase=0.0, duty=1.0)
        c = 0.4
        cfg = physics.SimConfig(contraction=c, contraction_radius=10.0)
        model = model_of(mesh, m, cfg)
        edges, metric = actuation.active_rest(model, jnp.float64(5.0))
        u = x[pairs[0, 1]] - x[pairs[0, 0]]
        u /= np.linalg.norm(u)
        fa = (1 - c) * np.outer(u, u) + (1 - c) ** -0.5 * (np.eye(3) - np.outer(u, u))
        assert np.linalg.det(fa) == pytest.approx(1.0, abs=1e-12)
        np.testing.assert_allclose(np.asarray(edges)[..., 0],
                                   np.asarray(model.rest_edges) @ fa.T, atol=1e-12)
        contracted = (x - x.mean(0)) @ fa.T
        rows = jnp.arange(model.mesh.tets.shape[0])
        _, cvals, _ = constraints.tet_terms(model, jnp.asarray(contracted)[:, :, None], rows,
                                            constraints.rest_shape(model, (edges, metric)))
        np.testing.assert_allclose(np.asarray(cvals)[:, :, 0], 0.0, atol=1e-9)
        _, at_rest, _ = constraints.tet_terms(model, jnp.asarray(x)[:, :, None], rows,
                                              constraints.rest_shape(model, (edges, metric)))
        assert np.all(np.asarray(at_rest)[:, 0, 0] > 0.1)  # isochoric term loaded
        np.testing.assert_allclose(np.asarray(at_rest)[:, 1, 0], 0.0, atol=1e-12)  # J - 1


def test_overlapping_muscles_never_contract_a_tet_beyond_the_contraction():
    # Two parallel muscles over the same tets, both firing: their weights are shared, so no
    # tet is shortened along them by more than `contraction`, and the active strain stays
    # isochoric and symmetric.
    mesh = bar()
    a, b = end_vertices(mesh)
    m = physics.Muscles.create([[a, b], [b, a]], period=10.0, phase=0.0, duty=1.0)
    c = 0.3
    model = model_of(mesh, m, physics.SimConfig(contraction=c, contraction_radius=1.0))
    edges, _ = actuation.active_rest(model, jnp.float32(5.0))
    # F_a = D_a D_m^-1 per tet
    fa = np.swapaxes(np.asarray(edges)[..., 0], 1, 2) @ np.asarray(model.rest_inverse)
    np.testing.assert_allclose(fa, np.swapaxes(fa, 1, 2), atol=1e-5)
    np.testing.assert_allclose(np.linalg.det(fa), 1.0, rtol=1e-5)
    along = fa[:, 0, 0]
    assert np.all(along >= (1 - c) * (1 - 1e-5)) and np.all(along < 1.0)
    assert along.min() == pytest.approx(1 - c, rel=1e-4)  # both weights 1/2: one full pull


def test_active_rest_of_a_population_matches_the_matrix_algebra():
    # The batched active rest shape (muscles in oblique directions, overlapping, bodies
    # firing differently) against the plain matrix algebra per tet and body:
    # G = sum w on m m^T, F_a = (I - k G) / det^(1/3), edges D_m F_a^T, metric
    # D_m^-1 F_a^-2 D_m^-T. (Oblique: along an axis F_a is diagonal, and an index summed
    # over the wrong axis would go unseen.)
    with jax.enable_x64(True):
        mesh = as_f64(caterpillar("low"))
        num, p = 10, 3
        rng = np.random.default_rng(0)
        pairs = rng.choice(int(mesh.num_vertices), (num, 2), replace=False)
        gaits = np.stack([rng.uniform(20, 80, (p, num)), rng.uniform(0, 30, (p, num)),
                          rng.uniform(0.2, 0.8, (p, num))], -1)
        m = gaitlib.to_muscles(np.broadcast_to(pairs, (p,) + pairs.shape), gaits)
        cfg = dataclasses.replace(presets.GAIT, smooth_wave=False)
        model = physics.init(mesh, physics.Material(), m, None, cfg, num_bodies=p)[0]
        t = 41.0
        edges, metric = actuation.active_rest(model, jnp.float64(t))
        on = np.asarray(actuation.square_wave(t, m.period, m.phase, m.duty)).T  # [M, P]
        u, w = np.asarray(model.fibre_direction), np.asarray(model.fibre_weight)
        d0, dinv = np.asarray(model.rest_edges), np.asarray(model.rest_inverse)
        k = 1 - (1 - cfg.contraction) ** 1.5
        assert np.any((on[:, None] * w).sum(0) > 0)  # some tets contracted
        for b in range(p):
            g = np.einsum("mt,mi,mj->tij", on[:, b, None] * w[:, :, b], u[..., b], u[..., b])
            a = np.eye(3) - k * g
            fa = a / np.cbrt(np.linalg.det(a))[:, None, None]
            fa2 = np.linalg.inv(fa @ fa)
            np.testing.assert_allclose(edges[..., b], d0 @ np.swapaxes(fa, 1, 2), atol=1e-14)
            np.testing.assert_allclose(metric[..., b], dinv @ fa2 @ np.swapaxes(dinv, 1, 2),
                                       rtol=1e-10, atol=1e-10)


def principal_length(mesh, positions):
    """The extent of a body along its longest principal axis (rotation-free)."""
    x = np.asarray(positions) - np.asarray(positions).mean(0)
    axis = np.linalg.eigh(x.T @ x)[1][:, -1]
    return float(np.ptp(x @ axis))


def test_a_contracting_bar_shortens_keeping_volume_and_momentum():
    # A free bar (no gravity, no ground) whose one muscle runs its length and covers every
    # tet: held on, it settles shortened by the contraction along its axis (the active rest
    # shape is the elastic energy's minimum), keeps its volume (the active strain is
    # isochoric), and its centroid does not move (the forces are internal).
    c = 0.2
    cfg = dataclasses.replace(FREE, contraction=c, contraction_radius=1.0, smooth_wave=True)
    with jax.enable_x64(True):
        mesh = as_f64(bar())
        a, b = end_vertices(mesh)
        m = physics.Muscles.create([[a, b]], period=1000.0, phase=0.0, duty=1.0)
        r = sim(mesh, physics.Material(), 240, muscles=m, config=cfg)
        ratio = principal_length(mesh, r.positions) / principal_length(mesh, mesh.vertices)
        assert ratio == pytest.approx(1 - c, rel=0.005)
        assert float(physics.volume(mesh, r.positions)) == pytest.approx(
            float(physics.volume(mesh)), rel=0.01)
        np.testing.assert_allclose(np.asarray(r.centroid[-1]), np.asarray(r.centroid[0]),
                                   atol=1e-6)
        assert not bool(r.failed)


def test_contraction_zero_is_no_muscle():
    # A muscle of contraction 0 leaves the rest shape as it is: a free, vibrating bar moves
    # as one without muscles, to float32 rounding (the programs differ, so their sums may be
    # ordered differently; no contact here amplifies that).
    mesh = bar()
    a, b = end_vertices(mesh)
    m = physics.Muscles.create([[a, b]], period=20.0, phase=0.0, duty=0.5)
    v0 = 0.3 * np.random.default_rng(0).standard_normal(mesh.vertices.shape)
    off = sim(mesh, physics.Material(), 30, muscles=m, initial_velocity=v0,
              config=dataclasses.replace(FREE, contraction=0.0))
    none = sim(mesh, physics.Material(), 30, initial_velocity=v0, config=FREE)
    moved = np.abs(np.asarray(none.positions) - np.asarray(mesh.vertices)).max()
    assert moved > 0.01
    np.testing.assert_allclose(np.asarray(off.positions), np.asarray(none.positions),
                               atol=2e-6)


def test_bad_contraction_settings_raise():
    with pytest.raises(ValueError, match="contraction must be in"):
        physics.SimConfig(contraction=0.6)
    with pytest.raises(ValueError, match="contraction_radius"):
        physics.SimConfig(contraction_radius=0.0)
    with pytest.raises(ValueError, match="muscle_model must be one of"):
        physics.SimConfig(muscle_model="cable")
    with pytest.raises(ValueError, match="muscle_radius=0.02 is the force"):
        physics.SimConfig(muscle_radius=0.02)


def random_gaits(mesh, num, seed=3):
    pairs = gait_material_muscles(mesh)
    lower, upper = gaitlib.bounds(len(pairs))
    gaits = gaitlib.uniform(jax.random.key(seed), num, lower, upper)
    return gaitlib.to_muscles(jnp.broadcast_to(pairs, (num,) + pairs.shape), gaits)


def test_the_strongest_contraction_cannot_launch_a_body():
    # Random gaits at the strongest contraction, on the stiffest material, where force
    # muscles of a few newtons launch bodies: none fails and no centroid rises by more than
    # 10 % of the body length (`bench.locomotion` has the table over strengths).
    body = caterpillar("low")
    length = float(np.ptp(np.asarray(body.vertices)[:, 0]))
    cfg = dataclasses.replace(presets.GAIT, contraction=0.5)
    muscles = random_gaits(body, 8)
    run = jax.jit(jax.vmap(lambda m: physics.simulate(body, physics.Material.best_guess(), 300,
                                                      muscles=m, config=cfg)))
    out = run(muscles)
    c = np.asarray(out.centroid)
    assert not np.any(np.asarray(out.failed))
    assert (c[:, :, 2].max(1) - c[:, 0, 2]).max() < 0.1 * length
    assert np.abs(c[:, -1, 0] - c[:, 0, 0]).max() > 0.005  # and they do move


def test_vmapped_contract_rollouts_equal_single_ones():
    body = caterpillar("low")
    muscles = random_gaits(body, 3, seed=5)
    cfg = presets.GAIT
    batched = jax.jit(jax.vmap(lambda m: physics.simulate(
        body, physics.Material.best_guess(), 40, muscles=m, config=cfg).centroid))(muscles)
    for i in range(3):
        one = jax.tree.map(lambda a: a[i], muscles)
        single = sim(body, physics.Material.best_guess(), 40, muscles=one, config=cfg)
        np.testing.assert_allclose(np.asarray(batched[i]), np.asarray(single.centroid),
                                   atol=2e-5)


def test_gradient_in_contraction_and_phase_matches_finite_differences():
    # Through a rollout of the contractile model, the reverse-mode gradient of the distance
    # in the contraction (a traced config leaf) and in a muscle's phase equals central
    # differences (float64, smoothed wave edges).
    with jax.enable_x64(True):
        mesh = as_f64(box(4, 2, 1, cell=0.05))
        a, b = end_vertices(mesh)

        def distance(c, phase):
            m = physics.Muscles(jnp.array([[a, b]]), jnp.array([30.0]), phase[None],
                                jnp.array([0.5]), jnp.array([True]))
            cfg = dataclasses.replace(presets.GAIT, substeps=8, contraction=c)
            r = physics.simulate(mesh, physics.Material(1.0, 1.0, 0.8, 0.1), 60, muscles=m,
                                 config=cfg)
            return r.centroid[-1, 0] - r.centroid[0, 0] + 0.1 * r.positions[b, 0]

        c0, p0 = jnp.float64(0.3), jnp.float64(7.0)
        g = jax.jit(jax.grad(distance, argnums=(0, 1)))(c0, p0)
        f = jax.jit(distance)
        eps = 1e-4
        fd_c = (f(c0 + eps, p0) - f(c0 - eps, p0)) / (2 * eps)
        fd_p = (f(c0, p0 + eps) - f(c0, p0 - eps)) / (2 * eps)
        assert abs(float(fd_c)) > 1e-4  # the contraction matters here
        assert float(g[0]) == pytest.approx(float(fd_c), rel=0.02, abs=1e-7)
        assert float(g[1]) == pytest.approx(float(fd_p), rel=0.02, abs=1e-7)
