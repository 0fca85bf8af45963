"""Gradients through the XPBD rollout (softjax.gradient): against finite differences, against
Coulomb's sliding law, checkpointed against plain, truncated windows, and gradient ascent.

Compilation dominates the cost here (15-30 s of CPU per value-and-gradient, whatever the
mesh or horizon), so each module-level function below is compiled once and shared: an x64
value-and-gradient of the distance (plain, and checkpointed), the x64 distance through
`physics.simulate`, one batched refinement, and a short one checkpointed and plain: about
150 s of CPU in all. The truncated-window
test compiles two more and runs with `-m slow`.
"""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from softjax import gait as gaitlib
from softjax import gradient, physics
from softjax.mesh import box

G = 9.81
NUM_STEPS = 120
SMOOTH = physics.SimConfig(smooth_wave=True, muscle_model="force", muscle_force=3.0)
GAIT = np.array([[40.0, 5.0, 0.5], [30.0, 13.0, 0.4]])
MATERIAL = np.array([0.7, 0.8, 0.7, 0.3])


def _mesh(dtype):
    mesh = box(3, 2, 1, cell=0.05)  # 0.15 x 0.1 x 0.05 m, bottom face on the ground
    return dataclasses.replace(mesh, vertices=mesh.vertices.astype(dtype))


def _pairs(mesh):
    """Two diagonal muscles across the block, `i32[2, 2]` (host)."""
    x = np.asarray(mesh.vertices)
    near = lambda p: int(np.argmin(np.linalg.norm(x - np.asarray(p), axis=1)))
    return np.array([[near([0, 0, 0.05]), near([0.15, 0.1, 0.05])],
                     [near([0.0, 0.1, 0.0]), near([0.15, 0.0, 0.05])]], np.int32)


@functools.cache
def _value_and_grad(checkpoint_every):
    """x64 `(gait, material, pairs, config, v0) -> ((distance, failed), (d/dgait, d/dmat))`."""
    with jax.enable_x64(True):
        mesh = _mesh(jnp.float64)

    def f(gait, material, pairs, config, v0):
        return gradient.distance(gait, material, mesh, pairs, NUM_STEPS, config,
                                 checkpoint_every=checkpoint_every, initial_velocity=v0)

    return jax.jit(jax.value_and_grad(f, (0, 1), has_aux=True))


def _x64_call(checkpoint_every, gait=GAIT, material=MATERIAL, config=SMOOTH, v0=(0, 0, 0),
              pairs=None):
    with jax.enable_x64(True):
        f64 = lambda a: jnp.asarray(a, jnp.float64)
        pairs = jnp.asarray(_pairs(_mesh(jnp.float32)) if pairs is None else pairs)
        (value, failed), (g_gait, g_mat) = _value_and_grad(checkpoint_every)(
            f64(gait), f64(material), pairs, config, f64(v0))
        return float(value), bool(failed), np.asarray(g_gait), np.asarray(g_mat)


# ------------------------------------------------------------------ reparametrisation
def test_logits_keep_every_value_inside_its_bounds_and_invert():
    z = jnp.array([[-50.0, -3.0, 0.0, 50.0], [2.0, -1.0, 30.0, -30.0]])
    values = physics.Material.as_array(gradient.material_from_logits(z))
    lower = np.array([lo for lo, _ in physics.MATERIAL_BOUNDS.values()])
    upper = np.array([hi for _, hi in physics.MATERIAL_BOUNDS.values()])
    assert np.all((values >= lower) & (values <= upper))
    inside = np.array([0.55, 0.65, 0.75, 0.5])
    back = gradient.material_from_logits(gradient.material_to_logits(inside))
    np.testing.assert_allclose(physics.Material.as_array(back), inside, rtol=1e-5)
    # the best guess sits on the stiffness bounds: the logit is finite, the value kept
    guess = physics.Material.best_guess()
    z = gradient.material_to_logits(guess)
    assert np.all(np.isfinite(z))
    np.testing.assert_allclose(physics.Material.as_array(gradient.material_from_logits(z)),
                               guess.as_array(), atol=1e-3)

    lower, upper = gaitlib.bounds(2)  # the GA's bounds
    np.testing.assert_allclose(lower[0], [20.0, 0.0, 0.1])
    np.testing.assert_allclose(upper[0], [200.0, 200.0, 0.9])
    gait = gradient.gait_from_logits(jnp.array([[-40.0, 0.0, 40.0], [1.0, -1.0, 0.5]]),
                                     lower, upper)
    assert np.all((gait >= lower) & (gait <= upper))
    back = gradient.gait_from_logits(gradient.gait_to_logits(GAIT, lower, upper), lower, upper)
    np.testing.assert_allclose(back, GAIT, rtol=1e-5)


# ------------------------------------------------------------------ gradients
@functools.cache
def _simulated_distance():
    """x64 distance from `physics.simulate` itself: a second implementation of the value."""
    with jax.enable_x64(True):
        mesh = _mesh(jnp.float64)
    pairs = jnp.asarray(_pairs(mesh))

    def f(gait, material):
        muscles = physics.Muscles(pairs, gait[:, 0], gait[:, 1], gait[:, 2],
                                  jnp.ones(len(pairs), bool))
        r = physics.simulate(mesh, physics.Material.from_array(material), NUM_STEPS,
                             muscles=muscles, config=SMOOTH)
        return jnp.linalg.norm(r.centroid[-1, :2] - r.centroid[0, :2])

    jitted = jax.jit(f)

    def call(gait, material):
        with jax.enable_x64(True):
            return float(jitted(jnp.asarray(gait, jnp.float64), jnp.asarray(material, jnp.float64)))

    return call


def test_gradients_match_central_finite_differences_for_every_parameter():
    value, failed, g_gait, g_mat = _x64_call(None)
    simulated = _simulated_distance()
    assert not failed and value > 0
    assert value == pytest.approx(simulated(GAIT, MATERIAL), rel=1e-9)
    # Contact makes the distance piecewise smooth, so steps large enough to straddle a kink
    # disagree: muscle 0's period gives 0.30, 0.78, 1.00 and 1.30 (x 1e-5) at relative steps
    # 1e-3, 1e-4, 1e-5 and 1e-6 (the gradient: 1.30). In float64 a 1e-6 step stays on one
    # piece and keeps 9 digits of the difference.
    rel = 1e-6
    for i, j in np.ndindex(GAIT.shape):
        eps = rel * (GAIT[i, j] if j < 2 else 1.0)
        e = np.zeros_like(GAIT)
        e[i, j] = eps
        fd = (simulated(GAIT + e, MATERIAL) - simulated(GAIT - e, MATERIAL)) / (2 * eps)
        name = gaitlib.FIELDS[j]
        assert abs(fd) > 1e-7, f"{name} of muscle {i} does not matter"
        assert g_gait[i, j] == pytest.approx(fd, rel=0.05), f"{name} of muscle {i}"
    for k, name in enumerate(gradient.MATERIAL_FIELDS):
        e = np.zeros(4)
        e[k] = rel
        fd = (simulated(GAIT, MATERIAL + e) - simulated(GAIT, MATERIAL - e)) / (2 * rel)
        assert abs(fd) > 1e-8, f"{name} does not matter"
        assert g_mat[k] == pytest.approx(fd, rel=0.05), name


@pytest.mark.slow  # 115 s: a second x64 value-and-gradient compilation
def test_checkpointed_rollout_gives_the_plain_value_and_gradient():
    plain = _x64_call(None)
    # 120 = 17 segments of 7 and a remainder of 1: both code paths of the segmentation
    checkpointed = _x64_call(7)
    assert checkpointed[0] == pytest.approx(plain[0], rel=1e-10)
    np.testing.assert_allclose(checkpointed[2], plain[2], rtol=1e-8, atol=1e-14)
    np.testing.assert_allclose(checkpointed[3], plain[3], rtol=1e-8, atol=1e-14)


def test_sliding_distance_gradient_follows_coulomb_law():
    # No muscle force: a block launched at v0 slides d = v0^2 / (2 mu g), so dd/dmu = -d / mu.
    mu, v0 = 0.6, 1.0
    material = np.array([1.0 - 1e-3, 1.0 - 1e-3, mu, 0.1])
    config = dataclasses.replace(SMOOTH, muscle_force=0.0)
    value, failed, g_gait, g_mat = _x64_call(None, material=material, config=config,
                                             v0=(v0, 0, 0))
    assert not failed
    assert value == pytest.approx(v0**2 / (2 * mu * G), rel=0.1)
    assert g_mat[2] == pytest.approx(-value / mu, rel=0.1)
    assert np.all(np.isfinite(g_gait)) and np.all(np.isfinite(g_mat))


def test_gradients_are_finite_at_rest_in_contact_and_at_zero_displacement():
    config = dataclasses.replace(SMOOTH, muscle_force=0.0)
    # resting on the ground under gravity: every vertex of the bottom face in contact
    value, failed, g_gait, g_mat = _x64_call(None, config=config)
    assert not failed and value < 1e-5  # settles by microns
    assert np.all(np.isfinite(g_gait)) and np.all(np.isfinite(g_mat))
    # no gravity and no force: nothing moves but rounding (~1e-18 m), where an unguarded
    # norm's gradient would blow up; at exactly zero the guarded norm's gradient is zero
    still = dataclasses.replace(config, gravity=0.0)
    value, failed, g_gait, g_mat = _x64_call(None, config=still)
    assert value < 1e-12
    assert np.all(np.isfinite(g_gait)) and np.all(np.isfinite(g_mat))
    assert np.all(jax.grad(gradient._safe_norm)(jnp.zeros(2)) == 0.0)
    # a muscle with both ends on one vertex: zero length (inactive), no NaN
    pairs = _pairs(_mesh(jnp.float32))
    pairs[1, 1] = pairs[1, 0]
    value, failed, g_gait, g_mat = _x64_call(None, pairs=pairs)
    assert not failed and np.all(np.isfinite(g_gait)) and np.all(np.isfinite(g_mat))
    np.testing.assert_array_equal(g_gait[1], 0.0)  # the inactive muscle's gait is irrelevant


def test_float32_gradient_through_a_fall_and_landing_is_the_float64_one():
    # A body falling at its rest shape is at rest to within rounding, where the isochoric
    # constraint sqrt(Ibar - 3) has no derivative; in float32 its rounding once made this
    # gradient overflow to NaN within 3 frames (before the landing, 4 frames in). After the
    # landing, positions moved in float32 (not displacements, `solver.step`) left the
    # derivative 1.5e-3 off float64's by frame 20; moved in displacements, 4e-7.
    from softjax.mesh import place_on_ground

    def height(dtype):
        mesh = place_on_ground(box(2, 1, 1, cell=0.1), 0.02)
        mesh = dataclasses.replace(mesh, vertices=mesh.vertices.astype(dtype))
        return lambda s: physics.simulate(mesh, physics.Material(s, s, 0.6, 0.5),
                                          20).centroid[-1, 2]

    g32 = float(jax.jit(jax.grad(height(jnp.float32)))(jnp.float32(0.9)))
    with jax.enable_x64(True):
        f64 = jax.jit(height(jnp.float64))
        g64 = float(jax.jit(jax.grad(height(jnp.float64)))(0.9))
        eps = 1e-6
        fd = (float(f64(0.9 + eps)) - float(f64(0.9 - eps))) / (2 * eps)
    assert abs(fd) > 1e-4  # the landing's rebound depends on the stiffness
    assert g64 == pytest.approx(fd, rel=1e-4)
    assert g32 == pytest.approx(g64, rel=1e-4)


@functools.cache
def _windowed(num_steps, window):
    with jax.enable_x64(True):
        mesh = _mesh(jnp.float64)

    def f(material, v0):
        cfg = dataclasses.replace(SMOOTH, muscle_force=0.0)
        run = lambda m, w, mode: gradient.distance(None, m, mesh, None, num_steps, cfg,
                                                   window=w, window_mode=mode,
                                                   initial_velocity=v0)[0]
        cases = {"last": (num_steps - window, "last"), "sum": (window, "sum")}
        return {k: jax.value_and_grad(run)(material, w, mode) for k, (w, mode) in cases.items()}

    return jax.jit(f)


@pytest.mark.slow  # two more value-and-gradient compilations (~30 s of CPU)
def test_truncated_windows_credit_only_their_own_steps():
    mu, v0, steps, window = 0.6, 1.0, NUM_STEPS, 3
    material = np.array([0.999, 0.999, mu, 0.1])
    with jax.enable_x64(True):
        out = _windowed(steps, window)(jnp.asarray(material), jnp.array([v0, 0.0, 0.0]))
    last, summed = (tuple(np.asarray(a) for a in out[k]) for k in ("last", "sum"))
    config = dataclasses.replace(SMOOTH, muscle_force=0.0)
    full = _x64_call(None, material=material, config=config, v0=(v0, 0, 0))
    # the value never changes: only the gradient is truncated
    assert last[0] == pytest.approx(full[0], rel=1e-12)
    assert summed[0] == pytest.approx(full[0], rel=1e-12)
    t_stop = v0 / (mu * G) / SMOOTH.dt  # ~10 steps
    assert window < t_stop < steps  # it still slides when "last"'s window begins, and stops
    # "last" (all but the first 3 steps): the slide from v(3) = v0 - 3 mu g dt on;
    # d/dmu of v(3)^2 / (2 mu g) at fixed v(3) is -v(3)^2 / (2 mu^2 g)
    v3 = v0 - window * mu * G * SMOOTH.dt
    assert last[1][2] == pytest.approx(-v3**2 / (2 * mu**2 * G), rel=0.1)
    # "sum" of 3-step windows: each window while sliding loses mu g tau^2 / 2 (tau = 3 dt)
    # at fixed entry velocity, d/dmu = -g tau^2 / 2; the last partial window adds its own
    tau = window * SMOOTH.dt
    whole = int(t_stop // window)
    v_end = v0 - whole * window * mu * G * SMOOTH.dt
    expected = -whole * G * tau**2 / 2 - v_end**2 / (2 * mu**2 * G)
    assert summed[1][2] == pytest.approx(expected, rel=0.15)
    assert abs(summed[1][2]) < 0.5 * abs(full[3][2])  # well short of the exact gradient


def test_a_checkpointed_refinement_of_a_batch_is_the_plain_one():
    # The refinement's case (`gait_material`, refine="gradient", horizons past 100 steps):
    # elites batched in the population layout, whose Gauss-Seidel pass is unrolled under a
    # custom_jvp, and the rollout checkpointed in segments. Staged out by the checkpoint, the
    # custom_jvp's function argument once kept a bool tracer (the tet mask) in its closure
    # and the derivative failed with a leaked tracer. Checkpointed, the refined batch is the
    # plain one, to float32 rounding.
    mesh = _mesh(jnp.float32)
    pairs = jnp.asarray(_pairs(mesh))
    gaits = jnp.asarray(np.stack([GAIT, GAIT[::-1]]), jnp.float32)
    materials = jnp.asarray(np.stack([MATERIAL, [0.5, 0.6, 0.9, 0.2]]), jnp.float32)

    def refine(every):
        return gradient.refine_elites(gaits, materials, mesh, pairs, 24, steps=1,
                                      learning_rate=0.1, checkpoint_every=every, config=SMOOTH)

    plain, ckpt = refine(None), refine(8)
    d_plain, d_ckpt = np.asarray(plain[2]["distance"]), np.asarray(ckpt[2]["distance"])
    assert np.all(d_plain > 5e-5)  # the muscles move the blocks (0.1-0.4 mm)
    # the checkpointed program is another compilation of the same arithmetic: float32
    # rounding apart (measured 3.5e-5 of the distance, 8.5e-6 of the gradient's norm, 4e-6
    # of the parameters after one Adam step)
    np.testing.assert_allclose(d_ckpt, d_plain, rtol=2e-4, atol=1e-7)
    assert np.all(np.asarray(plain[2]["grad_norm"]) > 0)
    np.testing.assert_allclose(ckpt[2]["grad_norm"], plain[2]["grad_norm"], rtol=1e-4)
    np.testing.assert_allclose(ckpt[0], plain[0], rtol=1e-4)  # after one Adam step
    np.testing.assert_allclose(ckpt[1], plain[1], rtol=1e-4)


# ------------------------------------------------------------------ the optimiser
@functools.cache
def _refine_batch():
    mesh = _mesh(jnp.float32)
    pairs = jnp.asarray(_pairs(mesh))

    def run(gaits, materials, train_mask=None):
        return gradient.refine_elites(gaits, materials, mesh, pairs, 100, steps=6,
                                      learning_rate=0.1, checkpoint_every=None, config=SMOOTH,
                                      train_mask=train_mask)

    return run


@pytest.mark.slow  # 3 compilations of 6 Adam steps through 100-step rollouts (2-3 min)
def test_refine_elites_ascends_and_treats_each_elite_independently():
    gaits = jnp.asarray(np.stack([GAIT, GAIT[::-1]]), jnp.float32)
    materials = jnp.asarray(np.stack([MATERIAL, [0.5, 0.6, 0.9, 0.2]]), jnp.float32)
    new_gaits, new_materials, history = _refine_batch()(gaits, materials)
    d = np.asarray(history["distance"])
    assert d.shape == (2, 7)
    # the best iterate is returned and it beats the start by a clear margin
    np.testing.assert_allclose(history["best"], d.max(axis=1))
    assert np.all(d.max(axis=1) > 1.2 * d[:, 0])
    lower, upper = gaitlib.bounds(2)
    assert np.all((new_gaits >= lower) & (new_gaits <= upper))
    best = np.asarray(history["best_step"])
    for b in range(2):
        np.testing.assert_allclose(new_gaits[b], history["gait"][b, best[b]], rtol=1e-6)
        np.testing.assert_allclose(new_materials[b], history["material"][b, best[b]], rtol=1e-6)
    # swapping the other elite for a different one leaves elite 0's refinement unchanged
    other = jnp.asarray(np.stack([GAIT, [[60.0, 30.0, 0.7], [25.0, 0.0, 0.2]]]), jnp.float32)
    again = _refine_batch()(other, materials.at[1].set(jnp.array([0.9, 0.4, 0.6, 0.8])))
    np.testing.assert_allclose(again[0][0], new_gaits[0], rtol=1e-5)
    np.testing.assert_allclose(again[2]["distance"][0], d[0], rtol=1e-5)
    # per-elite masks (the same compilation): elite 0 trains only its gait, elite 1 only its
    # material; the other kind stays exactly where it started, and both still ascend
    mask = {"gait": np.array([True, False]), "material": np.array([False, True])}
    _, _, masked = _refine_batch()(gaits, materials, mask)
    start = {k: np.asarray(masked[k][:, :1]) for k in ("gait", "material")}
    np.testing.assert_array_equal(masked["material"][0], np.broadcast_to(start["material"][0],
                                                                         (7, 4)))
    np.testing.assert_array_equal(masked["gait"][1], np.broadcast_to(start["gait"][1], (7, 2, 3)))
    assert np.ptp(np.asarray(masked["gait"][0]), axis=0).max() > 0
    assert np.ptp(np.asarray(masked["material"][1]), axis=0).max() > 0
    m = np.asarray(masked["distance"])
    assert np.all(m.max(axis=1) > m[:, 0])
    with pytest.raises(ValueError, match="train_mask"):
        _refine_batch()(gaits, materials, {"gait": np.array([True])})


def test_bad_options_raise_naming_the_argument():
    mesh = _mesh(jnp.float32)
    pairs = jnp.asarray(_pairs(mesh))
    gaits, mats = jnp.asarray(GAIT[None], jnp.float32), jnp.asarray(MATERIAL[None], jnp.float32)
    call = lambda **kw: gradient.refine_elites(
        gaits, mats, mesh, pairs, kw.pop("num_steps", 10), config=kw.pop("config", SMOOTH), **kw)
    with pytest.raises(ValueError, match="smooth_wave"):
        call(config=physics.SimConfig())
    with pytest.raises(ValueError, match="window"):
        call(window=11)
    with pytest.raises(ValueError, match="window_mode"):
        call(window=5, window_mode="middle")
    with pytest.raises(ValueError, match="checkpoint_every"):
        call(checkpoint_every=0)
    with pytest.raises(ValueError, match="train"):
        call(train=("muscles",))
    with pytest.raises(ValueError, match="num_steps"):
        call(num_steps=0)
    with pytest.raises(ValueError, match="gait"):
        gradient.refine_elites(gaits[0], mats, mesh, pairs, 10, config=SMOOTH)
    with pytest.raises(ValueError, match="margin"):
        gradient.material_to_logits(MATERIAL, margin=0.0)
