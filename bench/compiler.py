"""XLA's defaults against `softjax.compiler.jit` (no YNN fusions on the CPU); writes
BENCHMARKS.md.

Each case is compiled twice in one process, with `jax.jit` (XLA's defaults) and with
`softjax.compiler.jit`, and the two are timed in alternation, `--repeats` times each, so
that the shared machine's drift falls on both alike; the table gives the medians and their
ratio. The cases:

* population: the standard scene of `bench/physics.py` (16x4x4 cubes, 40 bodies, and 8x2x2,
  40 bodies; 4 substeps, Gauss-Seidel), `physics.simulate_population`;
* bodies: 16 different padded blocks as one disjoint mesh (`physics.simulate_bodies`, the
  developmental scheme's path; `bench/morphologies.py`'s batch);
* gradient: `jax.value_and_grad` of `gradient.distance` over 100 steps of the low
  caterpillar with its 8 muscles.

    python -m bench.compiler [--frames 100] [--repeats 7]
"""

from __future__ import annotations

import argparse
import os
import time

from bench.physics import measured, median_times_alternating, standard_scene, write_section

__all__ = ["main", "run", "table"]


def _cases(frames: int):
    import jax
    import jax.numpy as jnp

    from bench.morphologies import padded_batch
    from softjax import gait as gaitlib
    from softjax import gradient, physics
    from softjax import mesh as meshlib
    from softjax.coevo import gait_material

    cases = []
    for size in ("16x4x4", "8x2x2"):
        mesh, config, _ = standard_scene(size, 4)
        materials = physics.Material.from_array(
            jnp.tile(jnp.array([1.0, 1.0, 0.5, 0.5], jnp.float32), (40, 1)))

        def population(m, mesh=mesh, config=config):
            return physics.simulate_population(mesh, m, frames, config=config).centroid[:, -1]

        cases.append((f"population: {size} x 40, simulate_population",
                      int(mesh.num_tets) * 40 * frames, population, (materials,)))

    bodies, meshes = padded_batch()
    material = physics.Material(1.0, 1.0, 0.5, 0.5)
    config = physics.SimConfig(substeps=4)

    def disjoint(ms):
        return physics.simulate_bodies(ms, material, frames, config=config).centroid[:, -1]

    real = int(jnp.sum(meshes.tet_mask))
    cases.append((f"bodies: {len(bodies)} padded blocks, simulate_bodies", real * frames,
                  disjoint, (meshes,)))

    mesh = gait_material.body("low")
    pairs = jnp.asarray(meshlib.gait_material_muscles(mesh), jnp.int32)
    gait = gaitlib.peristaltic(mesh, pairs)
    mat = physics.Material.best_guess().as_array() * 0.999  # off the clip at s = 1

    def grad(g, m):
        return jax.value_and_grad(
            lambda g, m: gradient.distance(g, m, mesh, pairs, 100)[0], (0, 1))(g, m)

    cases.append(("gradient: value_and_grad of distance, low caterpillar, 100 steps",
                  int(mesh.num_tets) * 100, grad, (gait, mat)))
    return cases


def run(frames: int, repeats: int) -> list[dict]:
    import jax
    import numpy as np

    from softjax import compiler

    rows = []
    for name, work, fn, args in _cases(frames):
        fns = {}
        for kind, jit in (("jax.jit", jax.jit), ("compiler.jit", compiler.jit)):
            f = jit(fn)
            t0 = time.perf_counter()
            out = jax.block_until_ready(f(*args))
            fns[kind] = (f, time.perf_counter() - t0, out)
        a, b = (jax.tree.leaves(fns[k][2]) for k in ("jax.jit", "compiler.jit"))
        diff = max(float(np.max(np.abs(np.asarray(x) - np.asarray(y))))
                   for x, y in zip(a, b, strict=True))
        med = median_times_alternating({k: v[0] for k, v in fns.items()}, *args,
                                       repeats=repeats)
        rows.append({"case": name, "work": work, "first": {k: v[1] for k, v in fns.items()},
                     "run": med, "speedup": med["jax.jit"] / med["compiler.jit"],
                     "max_diff": diff})
        print(f"{name}: {med['jax.jit']:.3f} s vs {med['compiler.jit']:.3f} s, "
              f"{rows[-1]['speedup']:.2f}x, max difference {diff:.2g}", flush=True)
    return rows


def table(rows) -> str:
    lines = ["| case | jax.jit run s | compiler.jit run s | speed-up | tet-steps/s, compiler.jit "
             "| first call s (compile), jax.jit / compiler.jit | largest difference of the "
             "outputs |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['case']} | {r['run']['jax.jit']:.3f} | {r['run']['compiler.jit']:.3f} "
                     f"| {r['speedup']:.2f}x | {r['work'] / r['run']['compiler.jit']:.3g} "
                     f"| {r['first']['jax.jit']:.1f} / {r['first']['compiler.jit']:.1f} "
                     f"| {r['max_diff']:.2g} |")
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--output", default="BENCHMARKS.md")
    args = parser.parse_args(argv)
    load0 = os.getloadavg()
    rows = run(args.frames, args.repeats)
    load1 = os.getloadavg()
    body = (
        measured(f"python -m bench.compiler --frames {args.frames} --repeats {args.repeats}",
                 load0, load1)
        + " Each case compiled with `jax.jit` (XLA's defaults) and with "
        "`softjax.compiler.jit` (no YNN fusions, `softjax/compiler.py`), timed in "
        "alternation; run s is the median. tet-steps: "
        "real tets x bodies x frames (for the gradient, x steps of the forward pass).\n\n"
        + table(rows) + "\n")
    write_section(args.output, "Compiler options", body)
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
