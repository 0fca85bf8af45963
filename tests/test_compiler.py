"""softjax.compiler.jit: the numbers of jax.jit (to float rounding), without YNN fusions on
the CPU."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from softjax import compiler, physics
from softjax.mesh import box, place_on_ground


def _rollout(mesh, material, num_steps):
    return physics.simulate_population(mesh, material, num_steps,
                                       config=physics.SimConfig(substeps=4))


@pytest.fixture(scope="module")
def scene():
    # 8 bodies of 8x2x2 cubes: big enough for XLA to form YNN fusions (4x2x2 x 8 is not)
    materials = jnp.tile(jnp.array([1.0, 1.0, 0.5, 0.5]), (8, 1)).at[:, 2].set(
        jnp.linspace(0.5, 1.0, 8))
    return place_on_ground(box(8, 2, 2, cell=0.1), 0.05), physics.Material.from_array(materials)


def test_same_rollout_as_jax_jit_and_no_ynn_fusions_on_cpu(scene):
    mesh, material = scene
    ours = compiler.jit(_rollout, static_argnames=("num_steps",))
    plain = jax.jit(_rollout, static_argnames=("num_steps",))
    a, b = ours(mesh, material, num_steps=30), plain(mesh, material, num_steps=30)
    # the same to float rounding (the reductions sum in another order): 1e-6 m seen
    np.testing.assert_allclose(a.positions, b.positions, rtol=0, atol=1e-5)
    assert not np.any(a.failed)
    if jax.default_backend() == "cpu":
        assert "__ynn_fusion" in plain.lower(mesh, material, num_steps=30).compile().as_text()
        hlo = ours.lower(mesh, material, num_steps=30).compile().as_text()
        assert "__ynn_fusion" not in hlo
        assert compiler.options() == compiler.CPU_OPTIONS


def test_decorator_form_keeps_static_arguments_and_given_options():
    @functools.partial(compiler.jit, static_argnames=("n",))
    def power(x, n):
        return x**n

    assert float(power(jnp.float32(2.0), n=3)) == 8.0
    assert power.__name__ == "power"
    bad = compiler.jit(lambda x: x + 1, compiler_options={"xla_no_such_option": ""})
    with pytest.raises(Exception, match="xla_no_such_option"):
        bad(jnp.float32(1.0))


def test_nested_in_another_jit_runs_as_plain_jit():
    inner = compiler.jit(lambda x: jnp.sum(x * x, 0))
    outer = compiler.jit(lambda x: inner(x) + 1.0)
    x = jnp.arange(12.0).reshape(4, 3)
    np.testing.assert_allclose(outer(x), jnp.sum(x * x, 0) + 1.0)
    np.testing.assert_allclose(jax.grad(lambda x: jnp.sum(inner(x)))(x), 2 * x)
