"""What one Gauss-Seidel pass costs, part by part, on the standard scene; writes BENCHMARKS.md.

The standard scene's 16x4x4 block (`bench.physics`: 1280 tets, 38 colours) shared by 40
bodies, its vertices displaced 3 mm at random from the rest shape where the frame begins
(the form `solver.step` projects) so that every constraint is loaded; each part
runs `--passes` times in a `fori_loop` under `softjax.compiler.jit`, the parts timed in
turn for `--repeats` rounds (`run`), and is reported in ns per tet and body. The parts:

* the whole pass: `solver.gauss_seidel` with `solver.position_rows`, as `step` runs it
  (also for 8, 12 and 16 bodies: one vector of 8 floats, a population
  short of whole vectors, two vectors; `population_batch` pads the first two to 16);
* gathers and scatter-adds alone: each colour's `x[t]` and `a.at[t].add`, no arithmetic;
* `constraints.tet_terms` and the scatter of its gradients, without the multiplier step;
* the element costs behind the formulation (docs/performance.md): `jnp.cbrt`,
  `exp(log(x) / 3)` and `constraints.cube_root` on `[W, P]` rows, and a sum over the 3
  coordinates of `[W, 3, P]` as `jnp.sum` against two adds of slices (`constraints.sum3`),
  in ns per element.

    python -m bench.pass_parts [--passes 200] [--repeats 5]
"""

from __future__ import annotations

import argparse
import os

from bench.physics import measured, standard_scene, write_section

__all__ = ["main", "parts", "run", "table"]


def _scene(population: int):
    import jax
    import jax.numpy as jnp

    from softjax import physics
    from softjax.physics import solver

    mesh, config, _ = standard_scene("16x4x4", 24)
    full = lambda v: jnp.full((population,), v, jnp.float32)
    material = physics.Material(full(1.0), full(1.0), full(0.5), full(0.5))
    model, state = physics.init(mesh, material, config=config, num_bodies=population)
    # as `solver.step` runs a pass: displacements from where the frame began
    u = 0.003 * jax.random.normal(jax.random.PRNGKey(0), state.positions.shape)
    params = solver.Parameters(model, jnp.ones((population,), jnp.float32),
                               origin=state.positions)
    return model, params, config.dt / config.substeps, u


def parts(passes: int, population: int = 40):
    """`{name: (jitted function of x, work units per call, unit)}` and the positions."""
    import jax
    import jax.numpy as jnp

    from softjax import compiler
    from softjax.physics import constraints, solver

    model, params, h, x = _scene(population)
    table = model.mesh.tet_colours
    tets = int(model.mesh.num_tets)
    colours = table.shape[0]
    per_pass = tets * population

    def loop(body):
        return compiler.jit(lambda x: jax.lax.fori_loop(0, passes, body, x))

    update = solver.position_rows(model, params, h)

    def whole(_, a):
        return solver.gauss_seidel(model, a, update)

    def moves(_, a):  # every colour in turn, as the unrolled pass
        for colour in range(colours):
            t = model.mesh.tets[jnp.maximum(table[colour], 0)]
            a = a.at[t].add(a[t] * 1e-7)
        return a

    def terms(_, a):  # the terms of every colour, moved by their gradients: no 2 x 2 solve
        for colour in range(colours):
            idx = jnp.maximum(table[colour], 0)
            t, c, g = constraints.tet_terms(model, a, idx, params.rest, params.start)
            e = 1e-9 * (g[:, 0] + g[:, 1] + c[:, :1, None])
            a = a.at[t].add(jnp.concatenate([-jnp.sum(e, 1, keepdims=True), e], 1))
        return a

    w = table.shape[1]
    rows = 1.0 + 0.1 * jax.random.uniform(jax.random.PRNGKey(1), (w, population))
    vec = jax.random.normal(jax.random.PRNGKey(2), (w, 3, population))
    elements = w * population

    def elementwise(op, z):
        return compiler.jit(lambda z: jax.lax.fori_loop(
            0, passes * colours, lambda i, z: z + 1e-7 * jax.lax.optimization_barrier(op(z)), z))

    def whole_of(bodies):
        m, prm, hh, xx = _scene(bodies)
        upd = solver.position_rows(m, prm, hh)
        return (compiler.jit(lambda x: jax.lax.fori_loop(
            0, passes, lambda _, a: solver.gauss_seidel(m, a, upd), x)), xx,
            passes * tets * bodies, "tet and body")

    return {
        "the whole pass": (loop(whole), x, passes * per_pass, "tet and body"),
        "the whole pass, 8 bodies": whole_of(8),
        "the whole pass, 12 bodies": whole_of(12),
        "the whole pass, 16 bodies": whole_of(16),
        "gathers and scatter-adds alone": (loop(moves), x, passes * per_pass, "tet and body"),
        "`constraints.tet_terms` and the scatter, no multiplier step": (
            loop(terms), x, passes * per_pass, "tet and body"),
        "`jnp.cbrt` of `[W, P]`": (elementwise(jnp.cbrt, rows), rows, passes * colours * elements,
                                   "element"),
        "`exp(log(x) / 3)` of `[W, P]`": (
            elementwise(lambda z: jnp.exp(jnp.log(z) * (1.0 / 3.0)), rows), rows,
            passes * colours * elements, "element"),
        "`constraints.cube_root` of `[W, P]`": (elementwise(constraints.cube_root, rows), rows,
                                                passes * colours * elements, "element"),
        "`jnp.sum` over axis 1 of `[W, 3, P]`": (
            elementwise(lambda v: jnp.broadcast_to(jnp.sum(v * v, 1)[:, None], v.shape), vec),
            vec, passes * colours * elements, "row"),
        "two adds of slices (`constraints.sum3`)": (
            elementwise(lambda v: jnp.broadcast_to(constraints.sum3(v * v)[:, None], v.shape),
                        vec), vec, passes * colours * elements, "row"),
    }


def run(passes: int, repeats: int) -> list[dict]:
    """Each part compiled, then all timed in turn, `repeats` rounds, so that the shared
    machine's drift falls on every part alike: the rows with the median of each."""
    import time

    import jax
    import numpy as np

    cases = parts(passes)
    for fn, arg, _, _ in cases.values():
        jax.block_until_ready(fn(arg))  # compile
    times = {name: [] for name in cases}
    for _ in range(repeats):
        for name, (fn, arg, _, _) in cases.items():
            t0 = time.perf_counter()
            jax.block_until_ready(fn(arg))
            times[name].append(time.perf_counter() - t0)
    rows = []
    for name, (_, _, work, unit) in cases.items():
        rows.append({"part": name, "ns": float(np.median(times[name])) / work * 1e9, "unit": unit})
        print(f"{name}: {rows[-1]['ns']:.2f} ns per {unit}", flush=True)
    return rows


def table(rows) -> str:
    lines = ["| part | ns per |", "|---|---:|"]
    lines += [f"| {r['part']} | {r['ns']:.2f} per {r['unit']} |" for r in rows]
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--passes", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--output", default="BENCHMARKS.md")
    args = parser.parse_args(argv)
    load0 = os.getloadavg()
    rows = run(args.passes, args.repeats)
    load1 = os.getloadavg()
    body = (
        measured(f"python -m bench.pass_parts --passes {args.passes} --repeats {args.repeats}",
                 load0, load1)
        + " One process. The standard scene's 16x4x4 block (1280 tets, 38 colours), 40 "
        "bodies, vertices displaced 3 mm at random, float32; medians. What the formulation "
        "does about each row is in docs/performance.md.\n\n" + table(rows) + "\n")
    write_section(args.output, "The Gauss-Seidel pass", body)
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
