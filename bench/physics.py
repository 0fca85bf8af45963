"""Throughput of the XPBD solver on the standard scene; writes BENCHMARKS.md.

The standard scene: blocks of 0.1 m cubes, 5 tets per cube (8x2x2, 16x4x4 and 32x8x8 cubes),
dropped 0.1 m onto friction-0.5 ground, density 1000 kg/m³, E = 2.8e5 Pa, nu = 0.4, frames of
1/60 s, populations 1 and 40 sharing the mesh (`physics.simulate_population`). Each case runs
in its own process, so its compile time and peak memory are its own.

    python -m bench.physics                 # all cases, 1000 frames, writes BENCHMARKS.md
    python -m bench.physics --frames 200    # quicker
    python -m bench.physics --case 16x4x4 --population 40   # one case, prints JSON

"tet-frames/s" = tets x bodies x frames / wall seconds (after compilation); "tet-substeps/s"
multiplies by the substeps per frame. Sag is the relative loss of height of body 0 at rest
at the end, and volume its volume over the rest volume.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time
from datetime import date

__all__ = ["POPULATIONS", "SIZES", "machine", "main", "measured", "median_times_alternating",
           "run_case", "run_case_in_process", "standard_scene", "table", "time_jitted", "versions",
           "write_section"]

SIZES = ("8x2x2", "16x4x4", "32x8x8")
POPULATIONS = (1, 40)


def time_jitted(fn, *args, repeats: int):
    """Compile `softjax.compiler.jit(fn)` for `args`, run it `repeats` times: `(compile_s,
    median run_s, last output)`."""
    import jax
    import numpy as np

    from softjax import compiler

    t0 = time.perf_counter()
    compiled = compiler.jit(fn).lower(*args).compile()
    compile_s = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(compiled(*args))
        times.append(time.perf_counter() - t0)
    return compile_s, float(np.median(times)), out


def median_times_alternating(fns: dict, *args, repeats: int) -> dict:
    """Run each of the (compiled) `fns` on `args` in turn, `repeats` rounds, so that the
    shared machine's drift falls on all of them alike: `{name: median run s}`."""
    import jax
    import numpy as np

    times = {k: [] for k in fns}
    for _ in range(repeats):
        for k, f in fns.items():
            t0 = time.perf_counter()
            jax.block_until_ready(f(*args))
            times[k].append(time.perf_counter() - t0)
    return {k: float(np.median(v)) for k, v in times.items()}


def standard_scene(size: str, substeps: int):
    """The standard scene's block of `size` ("16x4x4") cubes lifted 0.1 m, and its
    `SimConfig`: `(mesh, config, height_m)`."""
    from softjax import physics
    from softjax.mesh import box, translate

    nx, ny, nz = (int(n) for n in size.split("x"))
    mesh = translate(box(nx, ny, nz, cell=0.1), [0.0, 0.0, 0.1])
    config = physics.SimConfig(substeps=substeps, young_max=2.8e5, poisson=0.4, density=1000.0)
    return mesh, config, nz * 0.1


def run_case(size: str, population: int, frames: int, repeats: int, substeps: int,
             batch_size: int | None = None) -> dict:
    import jax.numpy as jnp
    import numpy as np

    from softjax import physics
    from softjax.physics import rollout as physics_rollout

    mesh, config, height = standard_scene(size, substeps)
    full = lambda v: jnp.full((population,), v, jnp.float32)
    material = physics.Material(full(1.0), full(1.0), full(0.5), full(0.5))

    def rollout(material):
        r = physics.simulate_population(mesh, material, frames, config=config,
                                        batch_size=batch_size)
        return r.centroid[:, -1], r.positions[0], r.failed

    compile_s, run_s, (_, positions, failed) = time_jitted(rollout, material, repeats=repeats)
    batch = physics_rollout.population_batch(mesh, population) if batch_size is None else batch_size
    z = np.asarray(positions)[:, 2]
    num_tets = int(mesh.num_tets)
    rest_volume = float(physics.volume(mesh))
    return {
        "size": size,
        "population": population,
        "batch": batch,
        # x, v and x_prev of one batch: what one substep reads and writes (float32)
        "state_mb": 3 * mesh.vertices.shape[0] * 3 * batch * 4 / 1e6,
        "tets": num_tets,
        "frames": frames,
        "substeps": substeps,
        "compile_s": compile_s,
        "run_s": run_s,
        "tet_frames_per_s": num_tets * population * frames / run_s,
        "tet_substeps_per_s": num_tets * population * frames * substeps / run_s,
        "sag": float(1.0 - (z.max() - z.min()) / height),
        "volume": float(physics.volume(mesh, positions)) / rest_volume,
        "failed": bool(np.any(np.asarray(failed))),
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    }


def run_case_in_process(size: str, population: int, frames: int, repeats: int, substeps: int,
                        batch_size: int | None = None) -> dict:
    """`run_case` in a fresh process, so that its compile time and peak memory are its own."""
    cmd = [sys.executable, "-m", "bench.physics", "--case", size, "--population",
           str(population), "--frames", str(frames), "--repeats", str(repeats),
           "--substeps", str(substeps)]
    if batch_size is not None:
        cmd += ["--batch-size", str(batch_size)]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def machine() -> str:
    model = platform.processor() or "unknown CPU"
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{model}, {os.cpu_count()} logical cores"


def versions() -> str:
    import jax
    import jaxlib
    import numpy

    return (f"python {platform.python_version()}, jax {jax.__version__}, "
            f"jaxlib {jaxlib.__version__}, numpy {numpy.__version__}, "
            f"backend {jax.default_backend()}")


def measured(command: str, load_before, load_after) -> str:
    """A section's header: `Measured DATE on MACHINE (VERSIONS), `COMMAND`; load average
    (1 / 5 / 15 min) ... before and ... after.` (`os.getloadavg()` tuples)."""
    fmt = lambda load: " / ".join(f"{x:.2f}" for x in load)
    return (f"Measured {date.today().isoformat()} on {machine()} ({versions()}), `{command}`; "
            f"load average (1 / 5 / 15 min) {fmt(load_before)} before and {fmt(load_after)} "
            "after.")


def write_section(path: str, title: str, body: str) -> None:
    """Replace (or append) the section `## title` of a markdown file."""
    text = open(path).read() if os.path.exists(path) else "# Benchmarks\n"
    head = f"## {title}\n"
    if head in text:
        start = text.index(head)
        nxt = text.find("\n## ", start + len(head))
        text = text[:start] + head + body + (text[nxt:] if nxt >= 0 else "")
    else:
        text = text.rstrip("\n") + "\n\n" + head + body
    with open(path, "w") as f:
        f.write(text if text.endswith("\n") else text + "\n")


def table(rows: list[dict]) -> str:
    lines = [
        "| cubes | tets | bodies | frames | compile s | run s | tet-frames/s | tet-substeps/s "
        "| sag | volume | peak RSS MB |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['size']} | {r['tets']} | {r['population']} | {r['frames']} "
            f"| {r['compile_s']:.1f} | {r['run_s']:.2f} | {r['tet_frames_per_s']:.3g} "
            f"| {r['tet_substeps_per_s']:.3g} | {100 * r['sag']:.2f} % "
            f"| {100 * r['volume']:.2f} % | {r['peak_rss_mb']:.0f} |")
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--case", help="one size, e.g. 16x4x4 (prints JSON)")
    parser.add_argument("--population", type=int, default=40)
    parser.add_argument("--frames", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--substeps", type=int, default=4)
    parser.add_argument("--batch-size", type=int, default=None,
                        help="bodies simulated at once (default: physics.rollout.population_batch)")
    parser.add_argument("--output", default="BENCHMARKS.md")
    args = parser.parse_args(argv)
    if args.case:
        print(json.dumps(run_case(args.case, args.population, args.frames, args.repeats,
                                  args.substeps, args.batch_size)))
        return
    rows = []
    for size in SIZES:
        for population in POPULATIONS:
            repeats = 1 if size == "32x8x8" else args.repeats
            row = run_case_in_process(size, population, args.frames, repeats, args.substeps)
            rows.append(row)
            print(table([row]).splitlines()[-1], flush=True)
    body = (
        f"Measured {date.today().isoformat()} on {machine()} ({versions()}), "
        f"`python -m bench.physics --frames {args.frames} --substeps {args.substeps}`. "
        "The standard scene: blocks of 0.1 m cubes, 5 tets each, dropped 0.1 m onto "
        "friction-0.5 ground, material (1, 1, 0.5, 0.5), E_max = 2.8e5 Pa, nu = 0.4, "
        "density 1000 kg/m³, graph-coloured Gauss-Seidel, float32. Run time is the median of "
        "the repeats after compilation (one repeat for 32x8x8); the machine is shared, so "
        "compare ratios within one run.\n\n" + table(rows) + "\n"
    )
    write_section(args.output, "Physics", body)
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
