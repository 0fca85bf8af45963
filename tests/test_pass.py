"""The fast tet pass against a plain reference.

`constraints.tet_terms`, `multiplier_step` and `displacement` are written for XLA's CPU
emitters (docs/performance.md): slice sums, a cube root by `exp`/`log`, the rest shape's
products formed once a frame, optimisation barriers. The reference here is the textbook
form of the same XPBD step: the deformation gradient `F = D_s D_m^-1` of each tet, the
constraints `C_D = sqrt(J^(-2/3) tr F^T F - 3)` and `C_H = J - 1`, their gradients by
automatic differentiation, and the 2 x 2 solve, one tet and one body at a time."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from softjax import physics
from softjax.mesh import box, translate
from softjax.physics import constraints, solver


def reference_step(x4, dm_inv, inv_mass, stiff):
    """One tet's XPBD displacement `[4, 3]` from its positions `x4` `[4, 3]`, `D_m^-1`,
    inverse masses `[4]` and stiffness times `V0 h^2` `[2]`."""

    def values(x4):
        f = (x4[1:] - x4[0]).T @ dm_inv
        j = jnp.linalg.det(f)
        ibar = j ** (-2.0 / 3.0) * jnp.sum(f * f)
        return jnp.stack([jnp.sqrt(ibar - 3.0), j - 1.0])

    c = values(x4)
    g = jax.jacobian(values)(x4)  # [2, 4, 3]
    gram = jnp.einsum("av,avi,bvi->ab", jnp.broadcast_to(inv_mass, (2, 4)), g, g)
    lhs = jnp.eye(2) + stiff[:, None] * gram  # [G + A] multiplied through by diag(stiff)
    dlam = jnp.linalg.solve(lhs, -stiff * c)
    return inv_mass[:, None] * jnp.einsum("a,avi->vi", dlam, g)


def _scene(dtype, bodies=3):
    mesh = translate(box(4, 2, 2, cell=0.1), [0.0, 0.0, 0.1])
    mesh = jax.tree.map(lambda a: a.astype(dtype) if a.dtype.kind == "f" else a, mesh)
    config = physics.SimConfig(substeps=24, young_max=2.8e5, poisson=0.4, density=1000.0)
    material = physics.Material.from_array(
        jnp.asarray([[1.0, 1.0, 0.5, 0.5], [0.3, 0.7, 0.5, 0.5], [0.9, 0.35, 0.5, 0.5]],
                    dtype)[:bodies])
    model, state = physics.init(mesh, material, config=config, num_bodies=bodies)
    # every tet loaded: 3 % strains (3 mm on 10 cm cells), 30 % compressed in places
    x = state.positions + 0.003 * jax.random.normal(jax.random.PRNGKey(0),
                                                    state.positions.shape, dtype)
    return model, x, config.dt / config.substeps


def _one_colour(model, x, h, colour, origin=None):
    """The fast path's rows and displacements `[W, 4, 3, P]` for one colour of the table;
    with `origin`, as `solver.step` runs it: on displacements `x - origin` from a frame that
    began at `origin`."""
    params = solver.Parameters(model, jnp.ones(x.shape[-1], x.dtype), origin=origin)
    row = model.mesh.tet_colours[colour]
    idx = jnp.maximum(row, 0)
    a = x if origin is None else x - origin
    t, d = solver.position_rows(model, params, h)(a, idx, (row >= 0) & model.mesh.tet_mask[idx])
    return row, params, t, d


def _reference_colour(model, params, x, h, row):
    dm_inv = constraints.rest_inverse(model.mesh.vertices, model.mesh.tets)
    out = []
    for r in np.asarray(row):
        if r < 0:
            out.append(np.zeros((4, 3, x.shape[-1])))
            continue
        t = model.mesh.tets[r]
        stiff = params.stiffness(model, jnp.asarray([r]), h)[0]  # [2, P]
        per_body = [reference_step(x[t][:, :, b], dm_inv[r], model.inv_mass[t], stiff[:, b])
                    for b in range(x.shape[-1])]
        out.append(np.stack([np.asarray(d) for d in per_body], -1))
    return np.stack(out)


@pytest.mark.parametrize("moved", ["positions", "displacements"])
@pytest.mark.parametrize("colour", [0, 5])
def test_the_fast_tet_step_is_the_textbook_xpbd_step_in_float64(colour, moved):
    with jax.enable_x64(True):
        model, x, h = _scene(jnp.float64)
        # a frame that began elsewhere: 2 mm from these positions
        origin = (x + 0.002 * jax.random.normal(jax.random.PRNGKey(1), x.shape, x.dtype)
                  if moved == "displacements" else None)
        row, params, _, d = _one_colour(model, x, h, colour, origin)
        ref = _reference_colour(model, params, x, h, row)
        scale = np.max(np.abs(ref))
        assert scale > 1e-4  # the precondition: the tets are loaded and the step moves them
        np.testing.assert_allclose(np.asarray(d), ref, rtol=0, atol=1e-10 * scale)


def test_the_fast_tet_step_in_float32_is_within_float32_rounding_of_float64():
    with jax.enable_x64(True):
        model64, x64, h = _scene(jnp.float64)
        row, params, _, d64 = _one_colour(model64, x64, h, 0)
        ref = _reference_colour(model64, params, x64, h, row)
    model32, x32, _ = _scene(jnp.float32)
    _, _, _, d32 = _one_colour(model32, x64.astype(jnp.float32), h, 0)
    # the strain is formed from edge displacements, so float32 keeps a few ulps of it:
    # the displacement agrees to well under a part in 1e4 (1e-3 of a rounding of the
    # positions, 0.4 m * 6e-8, would be 2.4e-8 m; the steps here are ~1e-3 m)
    err = np.max(np.abs(np.asarray(d32, np.float64) - ref))
    assert err < 1e-4 * np.max(np.abs(ref))


def test_cube_root_is_the_library_cbrt_to_three_rounding_units():
    for dtype in (jnp.float32, jnp.float64):
        with jax.enable_x64(dtype == jnp.float64):
            x = jnp.geomspace(constraints.J_MIN, 20.0, 10001, dtype=dtype)
            eps = float(jnp.finfo(dtype).eps)
            exact = np.cbrt(np.asarray(x, np.float64))
            rel = np.abs(np.asarray(constraints.cube_root(x), np.float64) / exact - 1.0)
            assert rel.max() <= 3 * eps, (dtype, rel.max() / eps)


def test_cube_root_differentiates_as_the_cube_root_and_refuses_other_types():
    x = jnp.geomspace(constraints.J_MIN, 20.0, 101, dtype=jnp.float32)
    slope = jax.vmap(jax.grad(constraints.cube_root))(x)
    exact = 1.0 / (3.0 * np.cbrt(np.asarray(x, np.float64)) ** 2)
    np.testing.assert_allclose(np.asarray(slope, np.float64), exact, rtol=4e-7)
    with pytest.raises(TypeError, match="float16"):
        constraints.cube_root(jnp.ones(3, jnp.float16))


def test_stored_rows_are_the_rows_under_grad_and_vmap():
    # `stored` changes what XLA keeps, never a value or a derivative
    a = jnp.linspace(0.5, 2.0, 24, dtype=jnp.float32).reshape(4, 6)

    def f(a):
        x, y = constraints.stored(jnp.sin(a), a * a)
        return jnp.sum(x * y)

    np.testing.assert_allclose(np.asarray(jax.jit(f)(a)),
                               np.asarray(jnp.sum(jnp.sin(a) * a * a)), rtol=1e-6)
    np.testing.assert_allclose(np.asarray(jax.grad(f)(a)),
                               np.asarray(jnp.cos(a) * a * a + 2 * a * jnp.sin(a)), rtol=1e-6)
    per_row = jax.vmap(lambda r: jnp.stack(constraints.stored(r[None], 2 * r[None]), 0))(a)
    np.testing.assert_array_equal(np.asarray(per_row)[:, 1, 0], 2 * np.asarray(a))
