"""softjax beside MuJoCo flex at equal accuracy: each at the cheapest setting that gets the
standard scene's rest sag right; writes the "Peers at equal accuracy" section of BENCHMARKS.md.

`bench.peers` runs every engine at a fixed setting (softjax at 4 substeps, MuJoCo at 10), so
its ratios compare answers of different quality. Here each engine first climbs a ladder of
substep counts on one body of each scene (the 16x4x4 and 8x2x2 blocks of `bench.peers`,
dropped 0.1 m, 300 frames), and a count is accurate when the rest sag (the mean of the last 30
frames, `bench.peers.rest_measures`):

* agrees within 10 % with the same engine at 4x the substeps (converged in the step), and
* lies within 10 % of the mesh's own static answer: the bracket between the direct static
  solve with the base held and with it sliding (`physics.statics.rest_shape`, float64). The
  free column's `rho g H / 2E` is a sliding base's answer for a slender column; on the ground
  friction holds the base, partly or wholly, so either end of the bracket is physics, and a
  sag outside it is the solver's error.

The cheapest accurate count on every scene is the engine's setting. Then the timed rows, in
one run, at those settings: MuJoCo's best configuration in `bench.peers` (`mujoco.rollout`, 2
threads, 40 copies of a block) and softjax's `simulate_population` (40 bodies, float32) on one
XLA device and split over 2 host devices (`bench.devices.run_case`); each timed case in its
own process. Newton XPBD is left out: at its fixed setting it already ran 50-100x below
softjax (`bench.peers`), and its CPU kernels take minutes to build.

    python -m bench.peers_accuracy                 # ladders, timed rows, writes the section
    python -m bench.peers_accuracy --no-write --frames 30
    python -m bench.peers_accuracy --ladder-only   # the accuracy ladders alone
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from datetime import UTC, datetime

from bench.devices import host_devices_env
from bench.peers import (
    CELL,
    DENSITY,
    DROP,
    FRICTION,
    POISSON,
    YOUNG,
    load,
    lscpu,
    rest_measures,
    uptime,
    versions,
)
from bench.physics import write_section

__all__ = ["BODIES", "FRAMES", "LADDERS", "SAG", "SCENES", "TAIL", "THREADS", "TOLERANCE",
           "accurate", "cheapest", "ladder", "ladder_table", "main", "sag_mujoco", "sag_softjax",
           "softjax_config", "softjax_scene", "static_bracket", "time_case", "time_in_process",
           "timed_table"]

SCENES = ("16x4x4", "8x2x2")
LADDERS = {"mujoco": (4, 5, 6, 7, 8, 10, 12, 16), "softjax": (3, 4, 6, 8, 12, 16, 24)}
FRAMES = 300  # from the drop: every engine here is at rest by then
TAIL = 30  # frames averaged for the rest sag
TOLERANCE = 0.10
BODIES = 40
THREADS = 2


# ---------------------------------------------------------------------------------------
# Rest sag of one body, each engine

def sag_mujoco(cubes: str, substeps: int, frames: int = FRAMES) -> dict:
    import mujoco
    import numpy as np

    from bench.peers import mujoco_model

    model, data, vertices, tets, height = mujoco_model(cubes, substeps)
    rows = []
    for f in range(frames):
        mujoco.mj_step(model, data, substeps)
        if f >= frames - TAIL:
            mujoco.mj_forward(model, data)
            rows.append(rest_measures(vertices, np.array(data.flexvert_xpos[:len(vertices)]),
                                      tets, height))
    return _tail(rows)


def softjax_scene(cubes: str):
    from softjax import physics
    from softjax.mesh import box

    nx, ny, nz = (int(n) for n in cubes.split("x"))
    mesh = box(nx, ny, nz, cell=CELL)
    material = physics.Material(1.0, 1.0, FRICTION, 0.5)  # bench.physics's material
    return mesh, material, nz * CELL


def softjax_config(substeps: int):
    from softjax import physics

    return physics.SimConfig(substeps=substeps, young_max=YOUNG, poisson=POISSON,
                             density=DENSITY)


def sag_softjax(cubes: str, substeps: int, frames: int = FRAMES) -> dict:
    import numpy as np

    from softjax import compiler, physics
    from softjax.mesh import translate

    mesh, material, height = softjax_scene(cubes)
    mesh = translate(mesh, [0.0, 0.0, DROP])
    config = softjax_config(substeps)
    out = compiler.jit(lambda m: physics.simulate(m, material, frames, config=config,
                                                  record_every=1))(mesh)
    real = np.asarray(mesh.vertex_mask)
    rest = np.asarray(mesh.vertices, np.float64)[real]
    tets = np.asarray(mesh.tets)[np.asarray(mesh.tet_mask)]
    tail = np.asarray(out.frames, np.float64)[-TAIL:][:, real]
    row = _tail([rest_measures(rest, x, tets, height) for x in tail])
    row["failed"] = bool(out.failed)
    return row


def _tail(rows) -> dict:
    import numpy as np

    sag = np.array([r["sag"] for r in rows])
    return {"sag": float(np.mean(sag)), "sag_sd": float(np.std(sag)),
            "volume": float(np.mean([r["volume"] for r in rows]))}


def static_bracket(cubes: str) -> dict:
    """The mesh's static sag with its base held and sliding, and the free column's."""
    import numpy as np

    from softjax.physics import statics

    mesh, material, height = softjax_scene(cubes)
    real = np.asarray(mesh.vertex_mask)
    rest = np.asarray(mesh.vertices, np.float64)[real]
    tets = np.asarray(mesh.tets)[np.asarray(mesh.tet_mask)]
    out = {}
    for base in ("stuck", "sliding"):
        x = statics.rest_shape(mesh, material, softjax_config(1), base=base)[real]
        out[base] = rest_measures(rest, x, tets, height)["sag"]
    out["continuum"] = DENSITY * 9.81 * height / (2.0 * YOUNG)
    return out


SAG = {"mujoco": sag_mujoco, "softjax": sag_softjax}


def accurate(row: dict, fine: dict, bracket: dict) -> dict:
    """The two tests of the module docstring for one count (`row`) against 4x (`fine`)."""
    import math

    lo, hi = sorted((bracket["stuck"], bracket["sliding"]))
    sag = row["sag"]
    finite = math.isfinite(sag) and math.isfinite(fine["sag"]) and not row.get("failed")
    converged = finite and abs(sag - fine["sag"]) <= TOLERANCE * abs(fine["sag"])
    physical = finite and lo * (1 - TOLERANCE) <= sag <= hi * (1 + TOLERANCE)
    return {"converged": bool(converged), "physical": bool(physical),
            "accurate": bool(converged and physical)}


def ladder(engine: str, cubes: str, bracket: dict) -> list[dict]:
    rows, cache = [], {}
    sag = lambda n: cache.setdefault(n, SAG[engine](cubes, n))
    for n in LADDERS[engine]:
        row, fine = sag(n), sag(4 * n)
        rows.append({"engine": engine, "cubes": cubes, "substeps": n, **row,
                     "sag_4x": fine["sag"], **accurate(row, fine, bracket)})
        print(f"{engine} {cubes} {n:3d} substeps: sag {100 * row['sag']:.3f} % "
              f"(4x {100 * fine['sag']:.3f} %) {rows[-1]['accurate']}", flush=True)
    return rows


def cheapest(rows: list[dict]) -> int | None:
    """The fewest substeps accurate on every scene and at every count above it on the
    ladder (a count that passes between two that fail is luck, not a setting)."""
    counts = sorted({r["substeps"] for r in rows})
    ok = {n: all(r["accurate"] for r in rows if r["substeps"] == n) for n in counts}
    for i, n in enumerate(counts):
        if all(ok[m] for m in counts[i:]):
            return n
    return None


# ---------------------------------------------------------------------------------------
# Timed rows (each in its own process)

def time_case(engine: str, cubes: str, substeps: int, devices: int, frames: int,
              repeats: int) -> dict:
    if engine == "mujoco":
        from bench.peers import run_mujoco

        out = run_mujoco(cubes, BODIES, frames, repeats, substeps=substeps, threads=THREADS)
        tets, run_s, warm = out["tets"], out["run_s"], out["warmup_s"]
    else:
        from bench.devices import run_case as run_split
        from bench.physics import run_case

        out = (run_split(cubes, BODIES, frames, repeats, substeps) if devices > 1
               else run_case(cubes, BODIES, frames, repeats, substeps))
        tets, run_s, warm = out["tets"], out["run_s"], out["compile_s"]
    return {"engine": engine, "cubes": cubes, "substeps": substeps, "devices": devices,
            "bodies": BODIES, "frames": frames, "tets": tets, "run_s": run_s,
            "warmup_s": warm, "tet_frames_per_s": tets * BODIES * frames / run_s}


def time_in_process(engine, cubes, substeps, devices, frames, repeats) -> dict:
    cmd = [sys.executable, "-m", "bench.peers_accuracy", "--time", engine, cubes,
           str(substeps), str(devices), "--frames", str(frames), "--repeats", str(repeats)]
    before = load()
    out = subprocess.run(cmd, capture_output=True, text=True, env=host_devices_env(devices))
    if out.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{out.stderr[-2000:]}")
    row = json.loads(out.stdout.strip().splitlines()[-1])
    row["load"] = f"{before}-{load()}"
    return row


# ---------------------------------------------------------------------------------------
# Report

def ladder_table(rows, brackets) -> str:
    lines = ["| engine | cubes | static held / sliding / free column | substeps | rest sag "
             "| at 4x | volume | converged | in the bracket |",
             "|---|---|---|---:|---:|---:|---:|---|---|"]
    for r in rows:
        b = brackets[r["cubes"]]
        sag = f"{100 * r['sag']:.3f} %" if abs(r["sag"]) < 1 else "exploded"
        fine = f"{100 * r['sag_4x']:.3f} %" if abs(r["sag_4x"]) < 1 else "exploded"
        vol = f"{100 * r['volume']:.2f} %" if abs(r["sag"]) < 1 else "-"
        lines.append(
            f"| {r['engine']} | {r['cubes']} | {100 * b['stuck']:.3f} / "
            f"{100 * b['sliding']:.3f} / {100 * b['continuum']:.3f} % | {r['substeps']} "
            f"| {sag} | {fine} | {vol} | {'yes' if r['converged'] else 'no'} "
            f"| {'yes' if r['physical'] else 'no'} |")
    return "\n".join(lines)


def timed_table(rows) -> str:
    mj = [r for r in rows if r["engine"] == "mujoco"]
    best = max(mj, key=lambda r: r["tet_frames_per_s"]) if mj else None
    lines = ["| engine | substeps | cubes | bodies | devices / threads | warm-up s | run s "
             "| tet-frames/s | x best MuJoCo | load |", "|---|---:|---|---:|---|---:|---:|"
             "---:|---:|---|"]
    for r in rows:
        where = (f"{THREADS} threads (`mujoco.rollout`)" if r["engine"] == "mujoco"
                 else f"{r['devices']} device{'s' if r['devices'] > 1 else ''}")
        ratio = f"{r['tet_frames_per_s'] / best['tet_frames_per_s']:.3g}" if best else "-"
        lines.append(f"| {r['engine']} | {r['substeps']} | {r['cubes']} | {r['bodies']} "
                     f"| {where} | {r['warmup_s']:.1f} | {r['run_s']:.2f} "
                     f"| {r['tet_frames_per_s']:.3g} | {ratio} | {r['load']} |")
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=90, help="frames per timed rollout")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--ladder-only", action="store_true")
    parser.add_argument("--no-write", action="store_true")
    parser.add_argument("--time", nargs=4, metavar=("ENGINE", "CUBES", "SUBSTEPS", "DEVICES"),
                        help="time one case here and print JSON (used by the driver)")
    parser.add_argument("--output", default="BENCHMARKS.md")
    args = parser.parse_args(argv)
    if args.frames < 1 or args.repeats < 1:
        parser.error("--frames and --repeats must be at least 1")
    if args.time:
        engine, cubes, n, d = args.time
        if engine not in SAG:
            parser.error(f"--time: engine must be one of {list(SAG)}, got {engine!r}")
        print(json.dumps(time_case(engine, cubes, int(n), int(d), args.frames, args.repeats)))
        return
    started = datetime.now(UTC)
    load_before = uptime()
    brackets = {c: static_bracket(c) for c in SCENES}
    rows = [r for engine in SAG for c in SCENES for r in ladder(engine, c, brackets[c])]
    setting = {e: cheapest([r for r in rows if r["engine"] == e]) for e in SAG}
    print("cheapest accurate:", setting, flush=True)
    print(ladder_table(rows, brackets))
    if args.ladder_only:
        return
    if None in setting.values():
        raise SystemExit(f"no accurate setting on the ladder for {setting}")
    cases = [("mujoco", c, setting["mujoco"], 1) for c in SCENES]
    cases += [("softjax", c, setting["softjax"], d) for c in SCENES for d in (1, 2)]
    timed = []
    for case in cases:
        timed.append(time_in_process(*case, args.frames, args.repeats))
        r = timed[-1]
        print(f"{case}: {r['tet_frames_per_s']:.3g} tet-frames/s, load {r['load']}", flush=True)
    print(timed_table(timed))
    if args.no_write:
        return
    body = (
        f"Measured {started.strftime('%Y-%m-%d %H:%M')} UTC on {lscpu()}; {versions()}. "
        f"`python -m bench.peers_accuracy --frames {args.frames} --repeats {args.repeats}`; "
        f"load average (1, 5, 15 min) {load_before} before and {uptime()} after.\n\n"
        "Each engine at the cheapest substep count whose rest sag (one body, mean of the "
        f"last {TAIL} of {FRAMES} frames after the drop) agrees within 10 % with 4x the "
        "substeps and lies within 10 % of the mesh's static bracket (the direct static "
        "solve with the base held, and sliding; the free column's rho g H / 2E beside it), "
        "on both scenes, and at every count above it on the ladder (module docstring). "
        f"Cheapest accurate: MuJoCo {setting['mujoco']} substeps, softjax "
        f"{setting['softjax']}.\n\n" + ladder_table(rows, brackets) + "\n\nTimed at those "
        f"settings, {args.frames} frames from the drop, median of {args.repeats}, each case "
        "in its own process:\n\n" + timed_table(timed) + "\n")
    write_section(args.output, "Peers at equal accuracy", body)
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
