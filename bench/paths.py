"""The speed a user gets on the path they write: `jax.jit(jax.vmap(physics.simulate))` against
the population-innermost entry point, on the standard scene; writes BENCHMARKS.md.

Paths, all over a population of 40 materials (and, `+ muscles`, 40 gaits of 8 muscles) on
the standard scene's 16x4x4 block (bench.physics), timed in one process, alternating, so
that the ratios share the machine's drift:

* `jax.jit(jax.vmap(simulate))`: what the design card and JAX habit suggest; `simulate`'s
  batching rule sends it to the population-innermost layout;
* `jax.jit(jax.vmap(plain))`: the same with the rule bypassed (`init` and the rollout
  vmapped as JAX batches them): what that line cost before the rule;
* `compiler.jit(simulate_population)` and `jax.jit(simulate_population)`: the entry point.

    python -m bench.paths                 # 200 frames, writes BENCHMARKS.md
    python -m bench.paths --frames 50 --no-write
    SOFTJAX_XLA_FLAGS=0 python -m bench.paths   # plain jax.jit with XLA's default options
"""

from __future__ import annotations

import argparse
import time

from bench.physics import machine, median_times_alternating, standard_scene, versions, write_section

__all__ = ["main", "run", "table"]


def _muscles(mesh, population: int, count: int = 8):
    """`count` random muscles per body with random square waves (seeded)."""
    import jax.numpy as jnp
    import numpy as np

    from softjax import physics

    rng = np.random.default_rng(0)
    num_v = int(mesh.num_vertices)
    pairs = rng.integers(0, num_v, (population, count, 2)).astype(np.int32)
    pairs[..., 1] = np.where(pairs[..., 0] == pairs[..., 1], (pairs[..., 1] + 1) % num_v,
                             pairs[..., 1])
    return physics.Muscles(pairs=jnp.asarray(pairs),
                           period=jnp.asarray(rng.uniform(20, 60, (population, count)),
                                              jnp.float32),
                           phase=jnp.asarray(rng.uniform(0, 20, (population, count)),
                                             jnp.float32),
                           duty=jnp.asarray(rng.uniform(0.2, 0.8, (population, count)),
                                            jnp.float32),
                           active=jnp.ones((population, count), bool))


def run(frames: int, repeats: int, population: int = 40, size: str = "16x4x4",
        substeps: int = 16) -> list[dict]:
    import jax
    import jax.numpy as jnp

    from softjax import compiler, physics
    from softjax.physics import model as physics_model
    from softjax.physics import rollout as physics_rollout

    mesh, config, _ = standard_scene(size, substeps)
    full = lambda v: jnp.full((population,), v, jnp.float32)
    material = physics.Material(full(1.0), full(1.0), full(0.5), full(0.5))
    muscles = _muscles(mesh, population)

    def user(m, mu=None):
        return physics.simulate(mesh, m, frames, muscles=mu, config=config).centroid

    def plain(m, mu=None):  # the rule bypassed: JAX's own batching of the same code
        model, state = physics_model.init(mesh, m, mu, None, config)
        return physics_rollout._rollout(model, state, frames, None).centroid[0]

    def population_path(m, mu=None):
        return physics.simulate_population(mesh, m, frames, muscles=mu, config=config).centroid

    rows = []
    for label, args, axes in (("materials", (material,), (0,)),
                              ("materials + muscles", (material, muscles), (0, 0))):
        fns = {
            "jax.jit(jax.vmap(simulate))": jax.jit(jax.vmap(user, in_axes=axes)),
            "jax.jit(jax.vmap(plain))": jax.jit(jax.vmap(plain, in_axes=axes)),
            "compiler.jit(simulate_population)": compiler.jit(population_path),
            "jax.jit(simulate_population)": jax.jit(population_path),
        }
        compiled, compile_s = {}, {}
        for name, f in fns.items():
            t0 = time.perf_counter()
            compiled[name] = f.lower(*args).compile()
            compile_s[name] = time.perf_counter() - t0
        times = median_times_alternating(compiled, *args, repeats=repeats)
        tet_frames = int(mesh.num_tets) * population * frames
        fastest = min(times.values())
        for name in fns:
            rows.append({"over": label, "path": name, "compile_s": compile_s[name],
                         "run_s": times[name], "tet_frames_per_s": tet_frames / times[name],
                         "of_fastest": fastest / times[name]})
    return rows


def table(rows) -> str:
    lines = ["| over | path | tet-frames/s | of the fastest | run (s) | compile (s) |",
             "|---|---|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['over']} | `{r['path']}` | {r['tet_frames_per_s']:.3g} | "
                     f"{r['of_fastest']:.2f} | {r['run_s']:.3f} | {r['compile_s']:.1f} |")
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args(argv)
    import os

    flags = os.environ.get("SOFTJAX_XLA_FLAGS", "1") != "0"
    rows = run(args.frames, args.repeats)
    body = "\n".join([
        f"Standard scene 16x4x4 (1280 tets), 40 bodies, {args.frames} frames of 16 substeps; "
        f"medians of {args.repeats} alternating runs in one process. {machine()}; "
        f"{versions()}; {time.strftime('%Y-%m-%d')}. "
        + ("`python -m bench.paths` (XLA_FLAGS set by `import softjax`)." if flags else
           "`SOFTJAX_XLA_FLAGS=0 python -m bench.paths`: a plain `jax.jit` with XLA's "
           "default CPU options, as before `import softjax` set them."),
        "",
        table(rows),
    ])
    print(body)
    if not args.no_write:
        title = "The path a user writes" + ("" if flags else " (XLA's default options)")
        write_section("BENCHMARKS.md", title, body)


if __name__ == "__main__":
    main()
