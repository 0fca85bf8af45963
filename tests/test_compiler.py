"""softjax.compiler.jit: the numbers of jax.jit (to float rounding), without YNN fusions on
the CPU; and `import softjax` giving a plain jax.jit the same option."""

import functools
import json
import os
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from softjax import compiler, physics
from softjax.mesh import box, place_on_ground

ROOT = Path(__file__).resolve().parents[1]


def _rollout(mesh, material, num_steps):
    return physics.simulate_population(mesh, material, num_steps,
                                       config=physics.SimConfig(substeps=4))


def _scene():
    # 8 bodies of 8x2x2 cubes: big enough for XLA to form YNN fusions (4x2x2 x 8 is not)
    materials = jnp.tile(jnp.array([1.0, 1.0, 0.5, 0.5]), (8, 1)).at[:, 2].set(
        jnp.linspace(0.5, 1.0, 8))
    return place_on_ground(box(8, 2, 2, cell=0.1), 0.05), physics.Material.from_array(materials)


@pytest.fixture(scope="module")
def scene():
    return _scene()


_WITHOUT_FLAGS = """
import json, sys
import jax, numpy as np
sys.path.insert(0, "tests")
from test_compiler import _rollout, _scene
from softjax import compiler
mesh, material = _scene()
ours = compiler.jit(_rollout, static_argnames=("num_steps",))
plain = jax.jit(_rollout, static_argnames=("num_steps",))
a, b = ours(mesh, material, num_steps=30), plain(mesh, material, num_steps=30)
text = lambda f: f.lower(mesh, material, num_steps=30).compile().as_text()
print(json.dumps({"diff": float(np.abs(np.asarray(a.positions) - np.asarray(b.positions)).max()),
                  "failed": bool(np.any(np.asarray(a.failed))),
                  "ynn_plain": "__ynn_fusion" in text(plain),
                  "ynn_ours": "__ynn_fusion" in text(ours)}))
"""


@pytest.mark.skipif(jax.default_backend() != "cpu", reason="a CPU backend option")
def test_same_rollout_as_jax_jit_and_no_ynn_fusions_on_cpu():
    # Without the XLA_FLAGS that `import softjax` sets, a plain jax.jit forms YNN fusions
    # and compiler.jit does not; both give the same numbers to float rounding (the
    # reductions sum in another order: 1e-6 m seen).
    env = {**os.environ, "SOFTJAX_XLA_FLAGS": "0"}
    env.pop("XLA_FLAGS", None)
    proc = subprocess.run([sys.executable, "-c", _WITHOUT_FLAGS], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["ynn_plain"] and not out["ynn_ours"]
    assert out["diff"] < 1e-5 and not out["failed"]
    assert compiler.options() == compiler.CPU_OPTIONS


@pytest.mark.skipif(jax.default_backend() != "cpu", reason="a CPU backend option")
def test_import_softjax_gives_a_plain_jax_jit_the_fast_options(scene):
    # This process imported softjax before any backend started: XLA_FLAGS carries the option,
    # so a plain jax.jit of the solver has no YNN fusion either.
    assert "--xla_cpu_experimental_ynn_fusion_type=" in os.environ.get("XLA_FLAGS", "")
    mesh, material = scene
    plain = jax.jit(_rollout, static_argnames=("num_steps",))
    assert "__ynn_fusion" not in plain.lower(mesh, material, num_steps=30).compile().as_text()
    # once a backend runs, the flags can no longer change: nothing is touched
    assert compiler.set_xla_flags() is False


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
