"""The order and grouping of the solver's full passes over the edges; writes BENCHMARKS.md.

Two choices in `softjax.physics`, each timed here against the plain alternative in one
process, compiled side by side and run in alternation (`--repeats` each), so that the
shared machine's drift falls on both alike:

* spread rows (`physics._spread_rows`): the Jacobi edge pass and the damping pass visit the
  edge rows in a stride order instead of storage order. Edges are stored sorted by their
  first vertex, so in storage order a scatter adds into one vertex several times in a row,
  and each add waits for the one before it;
* chunked damping (`physics.DAMP_CHUNK_ROWS`, `DAMP_CHUNK_MIN_BODIES`): where many bodies
  share a mesh, the damping pass runs over chunks of 128 edges, so its intermediates stay in
  cache.

"storage order, one pass" is the solver as it was before both (the rows in storage order,
damping in one pass); "as shipped" is the solver's default. The cases:

* developmental: 20 grown bodies (`developmental.init` at key 0, 8 iterations, 4096-tet
  capacity) as one disjoint mesh, `developmental.simulate_grown` (averaged Jacobi, 8
  substeps, the scheme's evaluation);
* the standard scene of `bench/physics.py` at 16x4x4 and 8x2x2 cubes, 40 bodies, 4 substeps,
  Gauss-Seidel; 16x4x4 also under averaged Jacobi; 32x8x8 (batches of 8 bodies).

    python -m bench.row_order [--repeats 5]
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import os
from datetime import date

from bench.physics import machine, median_times_alternating, standard_scene, versions, write_section


@contextlib.contextmanager
def storage_order():
    """The solver with its edge passes in storage order and damping in one pass."""
    import numpy as np

    from softjax import physics

    saved = physics._spread_rows, physics.DAMP_CHUNK_MIN_BODIES
    physics._spread_rows = lambda n: np.arange(n, dtype=np.int32)
    physics.DAMP_CHUNK_MIN_BODIES = 1 << 30
    try:
        yield
    finally:
        physics._spread_rows, physics.DAMP_CHUNK_MIN_BODIES = saved


def _cases():
    import jax
    import jax.numpy as jnp

    from softjax import compiler, physics
    from softjax.coevo import developmental
    from softjax.lsystem import grow

    cfg = developmental.Config()
    genomes = developmental.init(jax.random.PRNGKey(0), cfg).genomes
    meshes = compiler.jit(jax.vmap(lambda g: grow(g, 8, cfg.capacity)))(genomes).mesh
    real = int(jnp.sum(meshes.tet_mask))
    steps = 50
    cases = [(f"developmental: {genomes.shape[0]} grown bodies ({real} of "
              f"{meshes.tet_mask.size} tet slots), simulate_grown, {steps} steps",
              real * steps * cfg.sim.substeps,
              lambda m: developmental.simulate_grown(m, cfg, steps).centroid, meshes)]
    for size, frames, solver in (("16x4x4", 100, "gauss_seidel"), ("8x2x2", 100, "gauss_seidel"),
                                 ("16x4x4", 100, "jacobi"), ("32x8x8", 20, "gauss_seidel")):
        mesh, config, _ = standard_scene(size, 4)
        config = dataclasses.replace(config, solver=solver)
        materials = physics.Material.from_array(
            jnp.tile(jnp.array([1.0, 1.0, 0.5, 0.5], jnp.float32), (40, 1)))

        def population(m, mesh=mesh, config=config, frames=frames):
            return physics.simulate_population(mesh, m, frames, config=config).centroid

        cases.append((f"standard scene {size} x 40, {solver}, {frames} frames",
                      int(mesh.num_tets) * 40 * frames * 4, population, materials))
    return cases


def run(repeats: int) -> list[dict]:
    import numpy as np

    from softjax import compiler

    rows = []
    for name, work, fn, arg in _cases():
        # a new function object for each: jax reuses a traced function's jaxpr otherwise
        compiled = {}
        with storage_order():
            compiled["storage order, one pass"] = compiler.jit(
                lambda a: fn(a)).lower(arg).compile()
        compiled["as shipped"] = compiler.jit(lambda a: fn(a)).lower(arg).compile()
        outs = {k: np.asarray(c(arg)) for k, c in compiled.items()}
        diff = float(np.nanmax(np.abs(outs["as shipped"] - outs["storage order, one pass"])))
        med = median_times_alternating(compiled, arg, repeats=repeats)
        rows.append({"case": name, "work": work, "run": med, "max_diff": diff,
                     "speedup": med["storage order, one pass"] / med["as shipped"]})
        print(f"{name}: {med['storage order, one pass']:.3f} s -> {med['as shipped']:.3f} s, "
              f"{rows[-1]['speedup']:.2f}x, largest difference {diff:.2g} m", flush=True)
    return rows


def table(rows) -> str:
    lines = ["| case | storage order, one pass: run s | as shipped: run s | speed-up "
             "| tet-substeps/s as shipped | largest difference of the centroids, m |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['case']} | {r['run']['storage order, one pass']:.3f} "
                     f"| {r['run']['as shipped']:.3f} | {r['speedup']:.2f}x "
                     f"| {r['work'] / r['run']['as shipped']:.3g} | {r['max_diff']:.2g} |")
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--output", default="BENCHMARKS.md")
    args = parser.parse_args(argv)
    load0 = os.getloadavg()
    rows = run(args.repeats)
    load1 = os.getloadavg()
    body = (
        f"Measured {date.today().isoformat()} on {machine()} ({versions()}), `python -m "
        f"bench.row_order --repeats {args.repeats}`; load average (1 / 5 / 15 min) "
        f"{load0[0]:.2f} / {load0[1]:.2f} / {load0[2]:.2f} before and {load1[0]:.2f} / "
        f"{load1[1]:.2f} / {load1[2]:.2f} after. The solver's full passes over the edges in "
        "storage order and in one pass, against the solver as shipped (edge rows in a "
        "stride order, damping in chunks of 128 edges where 16 or more bodies share a mesh; "
        "module docstring), compiled side by side and timed in alternation; run s is the "
        "median. The centroids differ only by float rounding (the sums are taken in "
        "another order).\n\n" + table(rows) + "\n")
    write_section(args.output, "Row order", body)
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
