"""Populations spread over devices (`softjax.sharding`): the same results on 1 and 2 devices
(to float32 precision: a member's arithmetic is the same, its batch's vectorisation is not).

XLA's CPU backend can pretend to have several devices
(`--xla_force_host_platform_device_count`), but only if told before JAX starts, so the
two-device checks run in a subprocess with that flag; the script prints what it measured
as JSON and the assertions are made here.
"""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from softjax import sharding

ROOT = Path(__file__).resolve().parents[1]

SCRIPT = textwrap.dedent("""
    import json, sys, tempfile
    import jax, jax.numpy as jnp, numpy as np
    from softjax import compiler, mesh as meshlib, physics, sharding
    from softjax import gait as gaitlib
    from softjax.coevo import SCHEMES, schemes
    from experiments.checkpoint import Checkpointer

    out = {"devices": len(jax.devices())}
    body = meshlib.place_on_ground(meshlib.box(3, 1, 1, cell=0.1))
    p = 5  # odd: two devices need one padded member
    key = jax.random.key(0)
    pairs = jax.random.randint(key, (p, 2, 2), 0, body.vertices.shape[0])
    lower, upper = gaitlib.bounds(2, 20.0, 120.0, 0.2, 0.8)
    gaits = gaitlib.uniform(jax.random.key(1), p, lower, upper)
    materials = jnp.tile(physics.Material.best_guess().as_array(), (p, 1))
    materials = materials.at[:, 2].set(jnp.linspace(0.2, 1.0, p))  # members differ
    run = jax.jit(lambda a, g, m: schemes.simulate_gaits(body, a, g, m, 60,
                                                         physics.SimConfig()))
    for n in (1, 2):
        sharding.use_devices(n)
        centroid, failed = run(pairs, gaits, materials)
        out[f"centroid_{n}"] = np.asarray(centroid[:, -1]).tolist()
        out[f"failed_{n}"] = np.asarray(failed).tolist()

    # A whole generation of a scheme (population 5 again) on 1 and on 2 devices.
    entry = SCHEMES["gait_muscle"]
    config = entry.Config(population=5, generations_each=2, switch_every=1, steps=40)
    for n in (1, 2):
        sharding.use_devices(n)
        state = entry.init(jax.random.key(3), config)
        state, metrics = entry.run_generation(state, config)
        out[f"fitness_{n}"] = np.asarray(metrics["fitness"]).tolist()
        # the next generation takes the state in the layout the first returned it
        with compiler.count_compiles() as compiled:
            jax.block_until_ready(entry.run_generation(state, config))
        out[f"recompiles_{n}"] = compiled.count

    # A state sharded over both devices saves and restores with its sharding.
    sharding.use_devices(2)
    state = sharding.shard_population({"genomes": jnp.arange(24).reshape(8, 3),
                                       "fitness": jnp.linspace(0.0, 1.0, 8)})
    folder = tempfile.mkdtemp()
    ckpt = Checkpointer(folder)
    ckpt.save(1, state, {"scheme": "test"})
    target = jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype,
                                                         sharding=x.sharding), state)
    back = ckpt.restore(1, target)
    ckpt.close()
    out["restored_equal"] = all(np.array_equal(np.asarray(back[k]), np.asarray(state[k]))
                                for k in state)
    out["restored_sharded"] = all(len(back[k].sharding.device_set) == 2 for k in back)
    print("RESULT " + json.dumps(out))
""")


@pytest.fixture(scope="module")
def two_devices():
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2",
               JAX_PLATFORMS="cpu")
    proc = subprocess.run([sys.executable, "-c", SCRIPT], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-4000:]
    line = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")][-1]
    return json.loads(line[len("RESULT "):])


def test_two_forced_host_devices_are_present(two_devices):
    assert two_devices["devices"] == 2


def test_rollouts_agree_on_one_and_two_devices(two_devices):
    one, two = np.array(two_devices["centroid_1"]), np.array(two_devices["centroid_2"])
    assert one.shape == (5, 3)
    assert np.ptp(one[:, 0]) > 0  # the members really differ, so a mix-up would show
    # Each member's arithmetic is the same whichever device runs it, but XLA vectorises a
    # batch of 5 and one of 3 differently (remainder lanes, fused multiply-adds): not
    # bitwise, but within what float32 keeps of this rollout, whose members lie up to
    # 2.5e-6 m from float64 after 60 steps (measured; the layouts differ by up to 7.5e-7).
    np.testing.assert_allclose(one, two, rtol=0, atol=2e-6)
    assert two_devices["failed_1"] == two_devices["failed_2"] == [False] * 5


def test_a_generation_agrees_on_one_and_two_devices(two_devices):
    one, two = np.array(two_devices["fitness_1"]), np.array(two_devices["fitness_2"])
    assert one.shape == (5,) and np.all(np.isfinite(one))
    np.testing.assert_allclose(one, two, rtol=1e-5, atol=1e-7)


def test_the_second_generation_compiles_nothing_on_one_or_two_devices(two_devices):
    # On two devices a generation returns its state replicated over both; an initial state
    # on one device made the second generation compile again (`sharding.replicate`).
    assert two_devices["recompiles_1"] == two_devices["recompiles_2"] == 0


def test_sharded_state_checkpoint_round_trips(two_devices):
    assert two_devices["restored_equal"] and two_devices["restored_sharded"]


def test_map_population_pads_and_cuts_back(monkeypatch):
    calls = []

    def fn(x, y):
        calls.append(x.shape)
        return {"sum": x + y, "first": x[:, 0]}

    x = np.arange(10.0).reshape(5, 2)
    out = sharding.map_population(fn, x, x)  # one device here: a plain call
    np.testing.assert_array_equal(out["sum"], 2 * x)
    assert calls == [(5, 2)]
    assert sharding.padded_size(5, 2) == 6 and sharding.padded_size(6, 3) == 6


def test_bad_device_choices_raise():
    with pytest.raises(ValueError, match="devices=99"):
        sharding.use_devices(99)
    with pytest.raises(ValueError, match="holds no device"):
        sharding.use_devices([])
    with pytest.raises(ValueError, match="leading axis"):
        sharding._leading((np.zeros(3), np.zeros(4)))
