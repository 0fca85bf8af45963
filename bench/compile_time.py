"""What the library's programs cost to compile on XLA's CPU backend; writes BENCHMARKS.md.

Most of the test suite's time, and the first minute of every run, is XLA compiling. Each
case is lowered and compiled once in this process (`jax.jit(f).lower(*args).compile()`,
with `softjax.compiler.options()`), and reported with the number of kernels (fusions) in
the compiled program:

* rollout: the low caterpillar with its 8 contractile muscles at `presets.GAIT`, 12 bodies,
  100 frames (`schemes.simulate_gaits`), its Gauss-Seidel pass unrolled over the colours
  (the default for a population) and looped (`solver.UNROLL_COLOURS = 0`);
* GA: `gait_material`'s two GAs, `ask` and `tell` (population 6), no rollout;
* generation: `gait_material`'s whole generation (population 6, low mesh, 100 steps): the
  rollout of both populations, the GAs and the generation's statistics;
* growth: one genome's `lsystem.grow` (Table 2, capacity 32).

With `--flags`, the generation (population 40, 200 steps) is also compiled and run under
each XLA option of `FLAGS`, each in a fresh process (XLA reads them at start-up): the
first generation's seconds (compile included), the median of the next three, and the
largest difference of the final state from the default's.

    python -m bench.compile_time [--flags]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

from bench.physics import measured, write_section

__all__ = ["FLAGS", "flag_run", "main", "programs", "table"]

FLAGS = ("--xla_backend_optimization_level=1", "--xla_backend_optimization_level=2",
         "--xla_llvm_disable_expensive_passes=true",
         "--xla_cpu_parallel_codegen_split_count=1",
         "--xla_cpu_enable_concurrency_optimized_scheduler=false")
"""XLA options that could trade run time for compile time (`--flags`)."""


def _compile(fn, *args, **static):
    import jax

    from softjax import compiler

    jax.clear_caches()  # no trace or compilation reused from an earlier case
    t0 = time.perf_counter()
    compiled = jax.jit(fn, static_argnames=tuple(static),
                       compiler_options=compiler.options() or None).lower(
        *args, **static).compile()
    seconds = time.perf_counter() - t0
    return seconds, compiled.as_text().count(" fusion(")


def programs() -> list[dict]:
    """Compile every case once: `[{case, compile_s, kernels}]`."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from softjax import gait as gaitlib
    from softjax import lsystem, physics
    from softjax import mesh as meshlib
    from softjax.coevo import gait_material, schemes
    from softjax.lsystem import growth
    from softjax.physics import presets, solver

    rows = []
    mesh = gait_material.body("low")
    pairs = jnp.asarray(meshlib.gait_material_muscles(mesh), jnp.int32)
    bodies = 12
    wave = gaitlib.peristaltic(mesh, pairs)
    gaits = jnp.broadcast_to(wave, (bodies,) + wave.shape)
    materials = jnp.tile(physics.Material.best_guess().as_array()[None], (bodies, 1))
    all_pairs = jnp.broadcast_to(pairs, (bodies,) + pairs.shape)

    default = solver.UNROLL_COLOURS
    for label, unroll in (("unrolled", default), ("looped", 0)):
        solver.UNROLL_COLOURS = unroll
        try:
            s, k = _compile(lambda a, g, m: schemes.simulate_gaits(mesh, a, g, m, 100,
                                                                   presets.GAIT),
                            all_pairs, gaits, materials)
        finally:
            solver.UNROLL_COLOURS = default
        rows.append({"case": f"rollout: low caterpillar, {bodies} bodies, 8 contractile "
                             f"muscles, `presets.GAIT`, colours {label}",
                     "compile_s": s, "kernels": k})

    config = gait_material.Config(population=6, generations=6, steps=100,
                                  end_resolution="low")
    state = gait_material.init(jax.random.key(0), config)
    params = schemes.dynamic_part(config)
    key = gait_material._compile_key(config, gait_material.UNCOMPILED_FIELDS)

    def ga(state, params):
        gait_ga, material_ga, ga_params = gait_material.strategies(key, params)
        _, k_gait, k_material = jax.random.split(jax.random.wrap_key_data(state.key), 3)
        g, _ = gait_ga.ask(k_gait, state.gait, ga_params)
        m, _ = material_ga.ask(k_material, state.material, ga_params)
        fitness = jnp.sum(g.reshape(g.shape[0], -1), 1) + jnp.sum(m, 1)
        return (gait_ga.tell(k_gait, g, fitness, state.gait, ga_params),
                material_ga.tell(k_material, m, fitness, state.material, ga_params))

    s, k = _compile(ga, state, params)
    rows.append({"case": "GA: gait_material's two GAs, ask and tell, population 6",
                 "compile_s": s, "kernels": k})
    s, k = _compile(gait_material._generation, state, mesh, params, jnp.int32(2), cfg=key)
    rows.append({"case": "generation: gait_material, population 6 (12 rollouts), low mesh, "
                         "100 steps", "compile_s": s, "kernels": k})

    capacity = lsystem.Capacity.of(32)
    genome, capacity, edge = growth._check_arguments(
        np.asarray(lsystem.TABLE2, np.int32), capacity, lsystem.spec.SEED_EDGE)
    s, k = _compile(lambda g, n: growth._grow_impl(g, n, capacity, edge), genome,
                    jnp.int32(3))
    rows.append({"case": "growth: one genome (Table 2), capacity 32", "compile_s": s,
                 "kernels": k})
    return rows


def flag_run(out: str) -> dict:
    """The `--flags` measurement in this process (its `XLA_FLAGS` set by the caller):
    gait_material at population 40, 200 steps, 4 generations; the final state's float
    leaves saved to `out` (npz)."""
    import jax
    import numpy as np

    from softjax.coevo import gait_material

    config = gait_material.Config(population=40, generations=4, steps=200,
                                  end_resolution="low")
    state = gait_material.init(jax.random.key(0), config)
    walls = []
    for _ in range(4):
        t0 = time.perf_counter()
        state, _ = gait_material.run_generation(state, config)
        jax.block_until_ready(state)
        walls.append(time.perf_counter() - t0)
    leaves = [np.asarray(x) for x in jax.tree.leaves(state)
              if np.issubdtype(np.asarray(x).dtype, np.floating)]
    np.savez(out, *leaves)
    return {"first_s": walls[0], "generation_s": float(np.median(walls[1:]))}


def _flag_rows(workdir: str) -> list[dict]:
    import numpy as np

    rows = []
    for flag in ("",) + FLAGS:
        out = os.path.join(workdir, f"state{len(rows)}.npz")
        env = dict(os.environ, XLA_FLAGS=flag)
        proc = subprocess.run([sys.executable, "-m", "bench.compile_time", "--flag-run", out],
                              env=env, capture_output=True, text=True, check=True)
        row = json.loads(proc.stdout.strip().splitlines()[-1])
        a, b = np.load(os.path.join(workdir, "state0.npz")), np.load(out)
        row["max_diff"] = max((float(np.max(np.abs(a[k] - b[k]))) for k in a.files
                               if a[k].size), default=0.0)
        row["flag"] = flag or "(none: softjax's default)"
        rows.append(row)
        print(row, flush=True)
    return rows


def table(rows, flag_rows=None) -> str:
    lines = ["| program | compile s | kernels |", "|---|---:|---:|"]
    lines += [f"| {r['case']} | {r['compile_s']:.1f} | {r['kernels']} |" for r in rows]
    if flag_rows:
        base = flag_rows[0]
        lines += ["", "gait_material, population 40 (80 rollouts), low mesh, 200 steps, under "
                  "each XLA option (a fresh process each):", "",
                  "| XLA option | first generation s (compile included) | generation s "
                  "(median of 3) | run time against the default | largest state difference |",
                  "|---|---:|---:|---:|---:|"]
        for r in flag_rows:
            lines.append(f"| `{r['flag']}` | {r['first_s']:.1f} | {r['generation_s']:.2f} "
                         f"| {r['generation_s'] / base['generation_s']:.2f}x "
                         f"| {r['max_diff']:.2g} |")
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--flags", action="store_true", help="also the XLA options of FLAGS")
    parser.add_argument("--flag-run", metavar="NPZ", help=argparse.SUPPRESS)
    parser.add_argument("--output", default="BENCHMARKS.md")
    args = parser.parse_args(argv)
    if args.flag_run:
        print(json.dumps(flag_run(args.flag_run)))
        return
    import tempfile

    load0 = os.getloadavg()
    rows = programs()
    for r in rows:
        print(r, flush=True)
    flag_rows = None
    if args.flags:
        with tempfile.TemporaryDirectory() as workdir:
            flag_rows = _flag_rows(workdir)
    load1 = os.getloadavg()
    command = "python -m bench.compile_time" + (" --flags" if args.flags else "")
    body = (measured(command, load0, load1)
            + " One compilation of each program in one process, on one core; kernels: the "
            "fusions of the compiled program. What the figures mean for the test suite is in "
            "docs/performance.md, \"Compile time\".\n\n" + table(rows, flag_rows) + "\n")
    write_section(args.output, "Compile time", body)
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
