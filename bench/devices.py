"""Throughput of a population split over 1, 2, ... devices (`softjax.sharding`).

The standard scene of `bench/physics.py` (16x4x4 cubes, 1280 tets, 40 bodies sharing the
mesh) rolled out through `sharding.map_population`, which splits the bodies over the
devices. On a CPU the devices are XLA's forced host devices
(`--xla_force_host_platform_device_count=N`): XLA runs one solver on about one thread, so
two host devices are the way to keep both cores of a 2-core machine busy. On a GPU host
the devices are the GPUs. Each device count runs in its own process (the flag must be set
before JAX starts).

    python -m bench.devices                    # 1 and 2 devices, writes BENCHMARKS.md
    python -m bench.devices --devices 1 2 4 --frames 200
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from datetime import date

from bench.physics import machine, standard_scene, time_jitted, versions, write_section

__all__ = ["host_devices_env", "main", "run_case", "table"]


def run_case(size: str, population: int, frames: int, repeats: int, substeps: int) -> dict:
    import jax
    import jax.numpy as jnp
    import numpy as np

    from softjax import physics, sharding

    mesh, config, _ = standard_scene(size, substeps)
    materials = jnp.tile(jnp.array([1.0, 1.0, 0.5, 0.5], jnp.float32), (population, 1))

    def shard(materials):
        r = physics.simulate_population(mesh, physics.Material.from_array(materials), frames,
                                        config=config)
        return r.centroid[:, -1], r.failed

    compile_s, run_s, (centroid, failed) = time_jitted(
        lambda m: sharding.map_population(shard, m), materials, repeats=repeats)
    tets = int(mesh.num_tets)
    return {
        "devices": len(jax.devices()),
        "platform": jax.devices()[0].platform,
        "size": size,
        "population": population,
        "tets": tets,
        "frames": frames,
        "substeps": substeps,
        "compile_s": compile_s,
        "run_s": run_s,
        "tet_frames_per_s": tets * population * frames / run_s,
        "tet_substeps_per_s": tets * population * frames * substeps / run_s,
        "centroid_z": float(np.asarray(centroid)[0, 2]),
        "failed": bool(np.any(np.asarray(failed))),
    }


def host_devices_env(n: int) -> dict:
    """The environment for a child process that should see `n` forced host devices:
    `os.environ` with the XLA flag added (on the CPU platform, for `n` > 1; else as is)."""
    env = dict(os.environ)
    if env.get("JAX_PLATFORMS", "cpu") == "cpu" and n > 1:
        env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") +
                            f" --xla_force_host_platform_device_count={n}").strip()
    return env


def table(rows: list[dict]) -> str:
    base = rows[0]["tet_frames_per_s"]
    lines = ["| devices | platform | cubes | bodies | frames | compile s | run s | tet-frames/s "
             "| tet-substeps/s | speed-up |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['devices']} | {r['platform']} | {r['size']} | {r['population']} "
                     f"| {r['frames']} | {r['compile_s']:.1f} | {r['run_s']:.2f} "
                     f"| {r['tet_frames_per_s']:.3g} | {r['tet_substeps_per_s']:.3g} "
                     f"| {r['tet_frames_per_s'] / base:.2f}x |")
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--case", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--devices", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--size", default="16x4x4")
    parser.add_argument("--population", type=int, default=40)
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--substeps", type=int, default=4)
    parser.add_argument("--output", default="BENCHMARKS.md")
    args = parser.parse_args(argv)
    if args.case:
        print(json.dumps(run_case(args.size, args.population, args.frames, args.repeats,
                                  args.substeps)))
        return
    rows = []
    for n in args.devices:
        env = host_devices_env(n)
        cmd = [sys.executable, "-m", "bench.devices", "--case", "--size", args.size,
               "--population", str(args.population), "--frames", str(args.frames),
               "--repeats", str(args.repeats), "--substeps", str(args.substeps)]
        out = subprocess.run(cmd, check=True, capture_output=True, text=True, env=env)
        rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
        print(table(rows).splitlines()[-1], flush=True)
    load = os.getloadavg()[0]
    body = (
        f"Measured {date.today().isoformat()} on {machine()} ({versions()}), load average "
        f"{load:.1f} at the end, `python -m bench.devices --frames {args.frames} --substeps "
        f"{args.substeps}`: the standard scene ({args.size} cubes, {args.population} bodies) "
        "split over N devices by `softjax.sharding.map_population` (on a CPU, N forced host "
        "devices, one process each). Median of the repeats after compilation; the speed-up "
        "is against the first row of the same run.\n\n" + table(rows) + "\n")
    write_section(args.output, "Devices", body)
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
