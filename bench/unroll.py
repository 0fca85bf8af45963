"""The Gauss-Seidel colour loop unrolled, looped, or as the solver does it: compile and run
time of a caterpillar population (shared mesh, 24-34 colours), one block, a value and
gradient through a small block, and a batch of grown bodies (one disjoint mesh, 48 colours);
writes BENCHMARKS.md '## Colour loop'.

This bench patches `physics.solver.gauss_seidel` in one process and times the variants in
alternation (medians).

    python -m bench.unroll [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from datetime import date
from pathlib import Path

from bench.physics import machine, median_times_alternating, versions, write_section

__all__ = ["ROOT", "VARIANTS", "main", "reading", "run", "table"]

ROOT = Path(__file__).resolve().parents[1]


def _gauss_seidel(unroll):
    """The solver's Gauss-Seidel pass with the scan's `unroll` fixed, for the forward pass
    and its derivative alike."""
    from softjax.physics import solver

    def gauss_seidel(model, a, update):
        colour = solver.colour_step(model, update)
        return solver._sweep(colour, a, model.mesh.tet_colours, (), unroll)

    return gauss_seidel


def _cases():
    """`[(name, colours, make)]`: `make()` gives `(fn, args)` traced under the patched loop."""
    import dataclasses

    import jax
    import jax.numpy as jnp
    import numpy as np

    from softjax import gait as gaitlib
    from softjax import lsystem
    from softjax import mesh as meshlib
    from softjax.coevo import developmental, gait_material, schemes
    from softjax.physics import model as physics_model

    cases = []
    cfg = gait_material.Config()
    for res in ("low", "medlow", "med"):
        mesh = gait_material.body(res)
        pairs = jnp.asarray(meshlib.gait_material_muscles(mesh), jnp.int32)
        pairs = jnp.broadcast_to(pairs, (12,) + pairs.shape)
        lower, upper = gait_material._bounds(cfg)
        gaits = gaitlib.uniform(jax.random.key(1), 12, lower, upper)
        mid = (np.asarray(gait_material.MATERIAL_LOWER)
               + np.asarray(gait_material.MATERIAL_UPPER)) / 2
        mats = jnp.tile(jnp.asarray(mid, jnp.float32), (12, 1))

        def make(mesh=mesh, pairs=pairs, gaits=gaits, mats=mats):
            return (lambda g, m: schemes.simulate_gaits(mesh, pairs, g, m, 240, cfg.sim)[0],
                    (gaits, mats))

        cases.append((f"caterpillar {res}, 12 bodies, 240 steps, {cfg.sim.substeps} substeps",
                      mesh.tet_colours.shape[0], make))
    from softjax import gradient, physics
    from softjax.mesh import box

    cube = box(4, 4, 4, cell=0.1)
    stiff = physics.Material(1.0, 1.0, 0.5, 1.0)

    def make_one():
        return (lambda m: physics.simulate(m, stiff, 120, config=physics.SimConfig()).centroid,
                (cube,))

    cases.append((f"one 0.4 m block (4x4x4 cells), 120 steps, {physics.SimConfig().substeps} "
                  "substeps", cube.tet_colours.shape[0], make_one))

    block = box(3, 2, 1, cell=0.05)
    x = np.asarray(block.vertices)
    near = lambda p: int(np.argmin(np.linalg.norm(x - np.asarray(p), axis=1)))
    block_pairs = jnp.array([[near([0, 0, 0.05]), near([0.15, 0.1, 0.05])],
                             [near([0.0, 0.1, 0.0]), near([0.15, 0.0, 0.05])]], jnp.int32)
    smooth = physics.SimConfig(smooth_wave=True)
    gait = jnp.array([[40.0, 5.0, 0.5], [30.0, 13.0, 0.4]])
    material = jnp.array([0.7, 0.8, 0.7, 0.3])

    def make_grad():
        f = lambda g, m: gradient.distance(g, m, block, block_pairs, 120, smooth)[0]
        return jax.value_and_grad(f, (0, 1)), (gait, material)

    cases.append(("value and gradient, 0.15 m block, 2 muscles, 120 steps, "
                  f"{smooth.substeps} substeps", block.tet_colours.shape[0], make_grad))
    dev = dataclasses.replace(developmental.Config(), population=8, iterations=6, max_tets=64,
                              steps=800)
    rows = [json.loads(line) for line in open(ROOT / "docs" / "toppling_runs.jsonl")]
    genomes = np.stack([np.asarray(r["genome"], np.int32) for r in rows[:8]])
    grown = jax.jit(jax.vmap(lambda g: lsystem.grow(g, 6, dev.capacity)))(genomes).mesh

    def make_dev():
        return (lambda m: developmental.simulate_grown(m, dev).centroid, (grown,))

    colours = jax.vmap(physics_model.colour)(grown).tet_colours.shape[1]
    cases.append((f"8 grown bodies (64 tets), {dev.steps} steps, {dev.sim.substeps} substeps",
                  colours, make_dev))
    return cases


VARIANTS = ("unrolled", "looped", "default")


def run(repeats: int) -> list[dict]:
    """One row a case: colours, and compile and run seconds for each of `VARIANTS`."""
    import jax

    from softjax import compiler
    from softjax.physics import solver

    original = solver.gauss_seidel
    impl = {"unrolled": _gauss_seidel(True), "looped": _gauss_seidel(1), "default": original}
    rows = []
    try:
        for name, colours, make in _cases():
            compiled, compile_s = {}, {}
            for label in VARIANTS:
                solver.gauss_seidel = impl[label]
                fn, args = make()
                start = time.perf_counter()
                exe = compiler.jit(fn).lower(*args).compile()
                compile_s[label] = time.perf_counter() - start
                jax.block_until_ready(exe(*args))
                compiled[label] = exe
            runs = median_times_alternating(compiled, *args, repeats=repeats)
            rows.append({"case": name, "colours": int(colours), "compile": compile_s,
                         "run": dict(runs)})
            print(json.dumps(rows[-1]), flush=True)
    finally:
        solver.gauss_seidel = original
    return rows


def table(rows: list[dict]) -> str:
    lines = ["| case | colours | compile unrolled / looped / default (s) | run unrolled / "
             "looped / default (s) | looped / unrolled run |",
             "|---|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['case']} | {r['colours']} | "
                     + " / ".join(f"{r['compile'][k]:.1f}" for k in VARIANTS) + " | "
                     + " / ".join(f"{r['run'][k]:.2f}" for k in VARIANTS)
                     + f" | {r['run']['looped'] / r['run']['unrolled']:.2f} |")
    return "\n".join(lines)


def reading(rows: list[dict]) -> str:
    """What the table says, as ratios of this run's rows."""
    ratio = lambda r, what, a, b: r[what][a] / r[what][b]
    pops = [r for r in rows if r["case"].startswith("caterpillar")]
    grad = [r for r in rows if r["case"].startswith("value and gradient")]
    one = [r for r in rows if r["case"].startswith("one ")]
    span = lambda xs: f"{min(xs):.2f}-{max(xs):.2f}x"
    out = [f"* A population's forward pass (the caterpillars): the loop runs "
           f"{span([ratio(r, 'run', 'looped', 'unrolled') for r in pops])} the unrolled time, "
           f"which compiles in {span([ratio(r, 'compile', 'unrolled', 'looped') for r in pops])}"
           " the loop's; the default unrolls it."]
    out += [f"* Under a gradient the loop runs {ratio(r, 'run', 'unrolled', 'looped'):.1f}x as "
            f"fast and compiles {ratio(r, 'compile', 'unrolled', 'looped'):.1f}x as fast: the "
            "default differentiates through the loop." for r in grad]
    out += [f"* One body: unrolled runs {ratio(r, 'run', 'looped', 'unrolled'):.1f}x as fast "
            f"but compiles in {ratio(r, 'compile', 'unrolled', 'looped'):.1f}x the time; one "
            "body is mostly a replay, an export or a test (one rollout each), so the default "
            "loops it." for r in one]
    return "\n".join(out) + "\n"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", default=str(ROOT / "BENCHMARKS.md"))
    args = parser.parse_args(argv)
    load0 = os.getloadavg()
    rows = run(args.repeats)
    load1 = os.getloadavg()
    body = (f"`python -m bench.unroll` ({date.today()}, {machine()}, {versions()}; medians of "
            f"{args.repeats} alternated runs; compile is one lowering and compilation, "
            f"through `softjax.compiler.jit`; load average (1 min) {load0[0]:.2f} before and "
            f"{load1[0]:.2f} after).\n\n"
            "The Gauss-Seidel pass is a `lax.scan` over the colour table. Unrolled, every "
            "colour is its own code in the substep; looped, one body is reused. The default "
            "(`physics.solver.gauss_seidel`) unrolls the forward pass of a population (P > 1) over "
            "a table of at most `UNROLL_COLOURS` colours (the caterpillars), loops one body and "
            "a longer table (grown bodies), and is differentiated through the loop (a "
            "`custom_jvp`).\n\n" + table(rows) + "\n\n" + reading(rows))
    write_section(args.out, "Colour loop", body)
    print(body)


if __name__ == "__main__":
    main()
