"""Does the physics depend on the solver's settings? Writes BENCHMARKS.md '## Fidelity'.

Five tables, each against physics rather than against the solver's earlier numbers:

* **sag**: blocks settling under their own weight, against the static equilibrium solved
  directly (`physics.statics.rest_shape`, base held by friction, and sliding) and the free
  column's `rho g H / 2E`, over substeps, both solvers ("auto": the mesh's own colouring;
  "hybrid": coloured in jit) and two meshes of the same body;
* **cantilever**: a beam clamped at one end, its tip drop against the same static solve on
  its mesh and on one twice as fine, and Euler-Bernoulli's `q L^4 / 8 E I`;
* **motion**: the distance the reference robots travel against the substeps (the caterpillar
  with the README's flank wave and a belly wave, contractile and with force muscles; Table 2
  grown 8 and 20 iterations and random grown bodies under the stiffness cycle), with the
  smallest tet volume ever reached (negative: turned inside out);
* **viscosity**: the contractile caterpillars again with less viscosity than the gait
  setting's;
* **cost**: wall seconds per simulated second of each setting, in this run.

Everything that is compared across substeps runs in float64, so that a table shows the
physics against the step alone (float32 follows it: tests/test_precision.py).

    python -m bench.fidelity              # 8 to 128 substeps, writes BENCHMARKS.md
    python -m bench.fidelity --quick      # 8 to 64 substeps
    python -m bench.fidelity --only motion   # one table, printed only
    python -m bench.fidelity --substeps 8,16,24,32,64,96   # these counts
    python -m bench.fidelity --rows outputs/fidelity.jsonl   # keep rows; rerun resumes

A long run compiles hundreds of rollouts; the compilation cache is cleared after each row
(a run once died of LLVM's "Cannot allocate memory" with every executable kept). With
`--rows`, each finished row is appended to the file and a rerun skips the rows it holds.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
from datetime import date

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["QUICK_SUBSTEPS", "Rows", "SAG_BODIES", "SUBSTEPS", "VISCOSITIES", "agrees",
           "agrees_at_4x",
           "cantilever_rows", "cost_rows", "f64", "height_loss", "low_gait_robots", "main",
           "motion_rows", "pct",
           "render", "robots", "rollout", "sag_rows", "uncoloured", "viscosity_rows"]

jax.config.update("jax_enable_x64", True)

from bench.locomotion import belly_wave, flank_wave  # noqa: E402
from bench.physics import machine, versions, write_section  # noqa: E402
from softjax import physics  # noqa: E402
from softjax.coevo import developmental  # noqa: E402
from softjax.lsystem import TABLE2, grow, random_genome  # noqa: E402
from softjax.mesh import caterpillar, place_on_ground  # noqa: E402
from softjax.mesh.shapes import box  # noqa: E402
from softjax.physics import rollout as physics_rollout  # noqa: E402
from softjax.physics import statics  # noqa: E402

SUBSTEPS = (8, 16, 24, 32, 64, 96, 128)  # 4x both defaults (24 and 32)
QUICK_SUBSTEPS = (8, 16, 32, 64)


class Rows:
    """Finished rows, kept in a JSON-lines file (or nowhere) so that a rerun resumes."""

    def __init__(self, path=None):
        self.path, self.rows = path, []
        if path and os.path.exists(path):
            with open(path) as f:
                self.rows = [json.loads(line) for line in f if line.strip()]

    def get(self, table, key, needed):
        """The stored row of `table` named `key` holding every field in `needed`, or None."""
        for row in reversed(self.rows):
            if row["table"] == table and row["key"] == key and all(k in row for k in needed):
                return row
        return None

    def add(self, table, key, row):
        row = {"table": table, "key": key, **row}
        print(json.dumps(row), flush=True)
        self.rows.append(row)
        if self.path:
            os.makedirs(os.path.dirname(self.path) or ".", exist_ok=True)
            with open(self.path, "a") as f:
                f.write(json.dumps(row) + "\n")
        jax.clear_caches()
        return row


def f64(mesh):
    return dataclasses.replace(mesh, vertices=mesh.vertices.astype(jnp.float64))


def uncoloured(mesh):
    return dataclasses.replace(mesh, edge_colours=None, tet_colours=None)


_sim = jax.jit(physics.simulate, static_argnames=("num_steps", "record_every"))


def rollout(mesh, material, steps, config, muscles=None, cycle=None, record_every=None,
            pinned=None):
    """`physics.simulate`, or with `pinned` vertices held (a clamp: zero inverse mass)."""
    if pinned is None:
        return _sim(mesh, material, steps, muscles=muscles, stiffness_cycle=cycle,
                    config=config, record_every=record_every)

    @jax.jit
    def run(mesh):
        model, state = physics.init(mesh, material, muscles, cycle, config)
        model = dataclasses.replace(model, inv_mass=jnp.where(pinned, 0.0, model.inv_mass))
        out = physics_rollout._rollout(model, state, steps, record_every)
        return jax.tree.map(lambda a: a[0], out)

    return run(mesh)


def height_loss(positions, height):
    z = np.asarray(positions)[..., 2]
    return 1.0 - (z.max(-1) - z.min(-1)) / height


# ------------------------------------------------------------------ sag
SAG_BODIES = {  # name: (cubes per side x, y, z, cell m)
    "column 0.2x0.2x0.4, 0.1 m cells": (2, 2, 4, 0.1),
    "column 0.2x0.2x0.4, 0.05 m cells": (4, 4, 8, 0.05),
    "cube 0.4, 0.1 m cells": (4, 4, 4, 0.1),
}


def sag_rows(substeps, store, frames=300):
    rows = []
    for name, (nx, ny, nz, cell) in SAG_BODIES.items():
        mesh, height = box(nx, ny, nz, cell=cell), nz * cell
        for s in (1.0, 0.8):
            needed = [f"{solver}_{n}" for solver in ("auto", "hybrid") for n in substeps]
            if (done := store.get("sag", f"{name} {s}", needed)) is not None:
                rows.append(done)
                continue
            material = physics.Material(s, s, 0.8, 1.0)
            cfg = physics.SimConfig()
            row = {"body": name, "stiffness": s, "tets": int(mesh.num_tets),
                   "continuum": cfg.density * cfg.gravity * height
                   / (2 * float(physics.young_modulus(s, cfg)))}
            for base in ("stuck", "sliding"):
                row[f"static_{base}"] = float(height_loss(
                    statics.rest_shape(mesh, material, base=base), height))
            for solver in ("auto", "hybrid"):
                m = f64(mesh) if solver == "auto" else uncoloured(f64(mesh))
                for n in substeps:
                    r = rollout(m, material, frames, physics.SimConfig(substeps=n),
                                record_every=10)
                    row[f"{solver}_{n}"] = float(np.mean(height_loss(r.frames[-10:], height)))
            rows.append(store.add("sag", f"{name} {s}", row))
    return rows


# ------------------------------------------------------------------ cantilever
def cantilever_rows(substeps, store, frames=300):
    """A 0.2 x 0.05 x 0.05 m beam at stiffness 1, clamped at x = 0, in no ground."""
    rows = []
    for cell in (0.025, 0.0125):
        needed = [f"auto_{n}" for n in substeps] if cell == 0.025 else []
        if (done := store.get("cantilever", str(cell), needed)) is not None:
            rows.append(done)
            continue
        n = round(0.05 / cell)
        mesh = box(round(0.2 / cell), n, n, cell=cell)
        mesh = dataclasses.replace(mesh, vertices=mesh.vertices - jnp.array(
            [float(mesh.vertices[:, 0].min()), 0.0, 0.0]))
        x = np.asarray(mesh.vertices)
        pinned = x[:, 0] < 1e-9
        tip = x[:, 0] > 0.2 - 1e-9
        material = physics.Material(1.0, 1.0, 0.8, 1.0)
        cfg = physics.SimConfig(ground=False)
        e = float(physics.young_modulus(1.0, cfg))
        q = cfg.density * cfg.gravity * 0.05 * 0.05
        row = {"cell": cell, "tets": int(mesh.num_tets),
               "euler_bernoulli": q * 0.2**4 / (8 * e * 0.05**4 / 12),
               "static": float(np.mean(x[tip, 2] - statics.rest_shape(
                   mesh, material, cfg, base="none", fixed=pinned)[tip, 2]))}
        if cell == 0.025:
            for n in substeps:
                r = rollout(f64(mesh), material, frames, dataclasses.replace(cfg, substeps=n),
                            record_every=10, pinned=jnp.asarray(pinned))
                drop = x[tip, 2][None] - np.asarray(r.frames)[-10:, tip, 2]
                row[f"auto_{n}"] = float(np.mean(drop))
        rows.append(store.add("cantilever", str(cell), row))
    return rows


# ------------------------------------------------------------------ motion
STIFF = physics.Material(1.0, 1.0, 0.8, 0.1)


def low_gait_robots():
    """The low caterpillar's robots at the gait setting (`robots`' first three)."""
    body, gait = caterpillar("low"), physics.presets.GAIT
    soft = physics.Material(0.3, 0.3, 0.8, 0.1)
    return [
        ("caterpillar, flank wave (README), GAIT", body, STIFF, flank_wave(body), None, 600,
         gait),
        ("caterpillar, belly wave, GAIT", body, STIFF, belly_wave(body), None, 600, gait),
        ("soft caterpillar (0.3), flank wave, GAIT", body, soft, flank_wave(body), None, 600,
         gait),
    ]


def robots():
    """The reference robots: `(name, mesh, material, muscles, cycle, steps, config)`.

    The caterpillar at the gait schemes' setting (`presets.GAIT`: contractile muscles,
    smoothed edges, viscosity 0.5) with the README's flank wave and the belly wave, stiff and
    soft, and the flank wave on the finer meshes of Table 1; the paper's force muscles with
    their edges switched instantly, which is what crawled before the contractile model and
    what the test of a ventral wave checks; grown bodies under the stiffness cycle at the
    developmental default (`presets.GROWN`)."""
    body = caterpillar("low")
    gait = physics.presets.GAIT
    # the force muscles as tests/test_physics.py's ventral-wave test runs them: 2 cm patches,
    # edges switched instantly, a faster wave (period 30, duty 1/2)
    force = dataclasses.replace(gait, muscle_model="force", smooth_wave=False, muscle_radius=0.02)
    fast_belly = belly_wave(body, period=30, duty=0.5)
    out = [
        *low_gait_robots(),
        *[(f"caterpillar {res} ({int(mesh.num_tets)} tets), flank wave, GAIT", mesh, STIFF,
           flank_wave(mesh), None, 600, gait)
          for res in ("medlow", "med", "high", "max") for mesh in [caterpillar(res)]],
        ("caterpillar, belly wave of period 30, force 2 N, hard edges, no viscosity", body,
         STIFF, fast_belly, None, 600, dataclasses.replace(force, muscle_force=2.0,
                                                           viscosity=0.0)),
        ("caterpillar, belly wave of period 30, force 4 N, hard edges, viscosity 0.5", body,
         STIFF, fast_belly, None, 600, dataclasses.replace(force, muscle_force=4.0)),
    ]
    cycle = physics.StiffnessCycle(200.0, 0.8)
    grown = [("Table 2, 8 iterations", TABLE2, 8, 256),
             ("Table 2, 20 iterations", TABLE2, 20, 1024)]
    with jax.enable_x64(False):  # the growth is written for 32-bit indices
        key = jax.random.key(7)
        for i in range(3):
            key, sub = jax.random.split(key)
            grown.append((f"random grammar {i}, 6 iterations", random_genome(sub, 7), 6, 512))
        meshes = [place_on_ground(jax.tree.map(np.asarray, grow(jnp.asarray(genome), n, cap).mesh))
                  for _, genome, n, cap in grown]
    for (name, _, _, _), mesh in zip(grown, meshes, strict=True):
        out.append((f"{name} ({int(mesh.num_tets)} tets), GROWN", mesh,
                    physics.Material.best_guess(), None, cycle, 800, physics.presets.GROWN))
    return out


def motion_rows(substeps, store):
    rows = []
    for name, mesh, material, muscles, cycle, steps, cfg in robots():
        needed = [f"{k}_{n}" for k in ("d", "v", "failed") for n in substeps]
        if (done := store.get("motion", name, needed)) is not None:
            rows.append(done)
            continue
        row = {"robot": name, "default_substeps": cfg.substeps}
        m = f64(mesh)
        if cycle is not None:  # coloured as the developmental scheme colours grown bodies
            m = developmental.colour_grown(uncoloured(m))
            cfg = developmental.body_sim(developmental.Config(sim=cfg))
        tets = np.asarray(mesh.tets)[np.asarray(mesh.tet_mask)]
        for n in substeps:
            r = rollout(m, material, steps, dataclasses.replace(cfg, substeps=n),
                        muscles=muscles, cycle=cycle, record_every=10)
            c = np.asarray(r.centroid)
            row[f"d_{n}"] = float(np.linalg.norm(c[-1, :2] - c[0, :2]))
            frames = np.asarray(r.frames)
            p = frames[:, tets]
            vol = np.linalg.det(p[:, :, 1:] - p[:, :, :1]) / 6.0
            p0 = np.asarray(mesh.vertices)[tets]
            rest = np.linalg.det(p0[:, 1:] - p0[:, :1]) / 6.0
            row[f"v_{n}"] = float((vol / rest).min())
            row[f"failed_{n}"] = bool(r.failed)
        rows.append(store.add("motion", name, row))
    return rows


VISCOSITIES = (0.0, 0.1)  # m^2/s, below presets.GAIT's 0.5


def viscosity_rows(substeps, store):
    """The low caterpillar's robots at the gait setting again, with less viscosity than it
    has."""
    rows = []
    for name, mesh, material, muscles, _cycle, steps, cfg in low_gait_robots():
        for nu in VISCOSITIES:
            key = f"{name}, viscosity {nu}"
            needed = [f"{k}_{n}" for k in ("d", "failed") for n in substeps]
            if (done := store.get("viscosity", key, needed)) is not None:
                rows.append(done)
                continue
            row = {"robot": name, "viscosity": nu}
            for n in substeps:
                r = rollout(f64(mesh), material, steps,
                            dataclasses.replace(cfg, substeps=n, viscosity=nu),
                            muscles=muscles, record_every=10)
                c = np.asarray(r.centroid)
                row[f"d_{n}"] = float(np.linalg.norm(c[-1, :2] - c[0, :2]))
                row[f"failed_{n}"] = bool(r.failed)
            rows.append(store.add("viscosity", key, row))
    return rows


# ------------------------------------------------------------------ cost
def cost_rows(substeps, frames=300, population=40):
    """Wall seconds per simulated second, float32: the README's flank wave at the gait
    setting, a population of 40 sharing the mesh, as the gait schemes evaluate."""
    from softjax import compiler

    body = caterpillar("low")
    rows = []
    for n, nu in [(n, nu) for nu in (0.0, 0.5) for n in substeps]:
        cfg = dataclasses.replace(physics.presets.GAIT, substeps=n, viscosity=nu)
        with jax.enable_x64(False):
            gait = flank_wave(body)
            mats = physics.Material(*(jnp.full(population, v, jnp.float32)
                                      for v in (1.0, 1.0, 0.8, 0.1)))
            gaits = jax.tree.map(lambda a: jnp.stack([a] * population), gait)
            run = compiler.jit(lambda m, g: physics.simulate_population(
                body, m, frames, muscles=g, config=cfg))
            jax.block_until_ready(run(mats, gaits))
            times = []
            for _ in range(3):
                t0 = time.perf_counter()
                jax.block_until_ready(run(mats, gaits))
                times.append(time.perf_counter() - t0)
        seconds = frames * cfg.dt
        rows.append({"substeps": n, "viscosity": nu, "population": population,
                     "wall_per_sim_s": float(np.median(times)) / seconds})
        print(json.dumps(rows[-1]), flush=True)
    return rows


# ------------------------------------------------------------------ report
def pct(x):
    return f"{100 * x:.3f} %"


def agrees(coarse: float, fine: float, failed: bool) -> bool:
    """The fidelity goal: a distance at the default substeps within 15 % + 2 mm of the one at
    4x them, without failing at the default."""
    return abs(coarse - fine) <= 0.15 * abs(fine) + 0.002 and not failed


def agrees_at_4x(row: dict, n: int) -> str:
    """"yes" or "no" (`agrees`) for a row's distances at `n` and 4n substeps, "" when the
    row lacks 4n."""
    if f"d_{4 * n}" not in row:
        return ""
    return "yes" if agrees(row[f"d_{n}"], row[f"d_{4 * n}"], row[f"failed_{n}"]) else "no"


def render(sag, cant, motion, visc, cost, substeps) -> str:
    out = []
    cols = " | ".join(f"{n}" for n in substeps)
    out.append("### Sag under self-weight (height lost, float64, mean of the last 10 "
               "recorded frames of 300)\n")
    out.append("`static` is the direct solve of the equilibrium (`physics.statics.rest_shape`) "
               "on the same mesh, with its base held (`stuck`, what friction does here) or free "
               "to slide; `continuum` is the free column's `rho g H / 2E`. The solver columns "
               "are substeps per frame.\n")
    out.append(f"| body | stiffness | tets | continuum | static, stuck | static, sliding | "
               f"solver | {cols} |")
    out.append("|---|---:|---:|---:|---:|---:|---|" + "---:|" * len(substeps))
    for r in sag:
        for solver in ("auto", "hybrid"):
            vals = " | ".join(pct(r[f"{solver}_{n}"]) for n in substeps)
            out.append(f"| {r['body']} | {r['stiffness']} | {r['tets']} | {pct(r['continuum'])}"
                       f" | {pct(r['static_stuck'])} | {pct(r['static_sliding'])} | {solver} | "
                       f"{vals} |")
    out.append("\n### Cantilever tip drop (0.2 x 0.05 x 0.05 m, stiffness 1, clamped at one "
               "end, float64)\n")
    out.append(f"| cells | tets | Euler-Bernoulli | static solve | {cols} |")
    out.append("|---:|---:|---:|---:|" + "---:|" * len(substeps))
    for r in cant:
        vals = " | ".join(f"{1000 * r[f'auto_{n}']:.2f} mm" if f"auto_{n}" in r else ""
                          for n in substeps)
        out.append(f"| {r['cell']} m | {r['tets']} | {1000 * r['euler_bernoulli']:.2f} mm | "
                   f"{1000 * r['static']:.2f} mm | {vals} |")
    out.append("\n### Distance travelled against the substeps (float64)\n")
    out.append("Each robot runs the setting its name ends with (`physics.presets.GAIT`: "
               "contractile muscles, smoothed edges, viscosity 0.5 m²/s; `presets.GROWN`), "
               "at the substeps of each column, the caterpillars for 600 frames and the grown "
               "bodies for 800 under the stiffness cycle (200 frames, 100 % / 80 %). "
               "Distance in the ground plane; in brackets the smallest tet volume reached "
               "over the rest volume (below 0: a tet turned inside out). Agrees at 4x: "
               "the distance at the default substeps within 15 % + 2 mm of that at 4x, "
               "not failed.\n")
    out.append(f"| robot | default substeps | {cols} | agrees at 4x |")
    out.append("|---|---:|" + "---:|" * len(substeps) + "---|")
    for r in motion:
        vals = " | ".join(f"{100 * r[f'd_{n}']:.2f} cm ({r[f'v_{n}']:.2f})"
                          + (" failed" if r[f"failed_{n}"] else "") for n in substeps)
        out.append(f"| {r['robot']} | {r['default_substeps']} | {vals} | "
                   f"{agrees_at_4x(r, r['default_substeps'])} |")
    out.append("\n### The contractile caterpillars with less viscosity (float64)\n")
    out.append("`GAIT` with `viscosity=nu` below its 0.5 m²/s: each substep every tet's "
               "strain rate decays at `nu / l^2` per second "
               "(`physics.damping.strain_rate_decay`); 600 frames.\n")
    out.append(f"| robot | viscosity (m²/s) | {cols} | agrees at 4x |")
    out.append("|---|---:|" + "---:|" * len(substeps) + "---|")
    for r in visc:
        vals = " | ".join(f"{100 * r[f'd_{n}']:.2f} cm" + (" failed" if r[f"failed_{n}"] else "")
                          for n in substeps)
        out.append(f"| {r['robot']} | {r['viscosity']} | {vals} | "
                   f"{agrees_at_4x(r, physics.presets.GAIT.substeps)} |")
    out.append("\n### Cost (float32, wall seconds per simulated second)\n")
    out.append("The README's flank wave at `GAIT`, a population of 40 sharing the mesh "
               "(`physics.simulate_population` under `softjax.compiler.jit`), 300 frames, "
               "median of 3.\n")
    out.append("| substeps | viscosity (m²/s) | wall s per simulated s |")
    out.append("|---:|---:|---:|")
    for r in cost:
        out.append(f"| {r['substeps']} | {r['viscosity']} | {r['wall_per_sim_s']:.3f} |")
    return "\n".join(out) + "\n"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="8 to 64 substeps")
    parser.add_argument("--only", choices=("sag", "cantilever", "motion", "viscosity", "cost"))
    parser.add_argument("--substeps", help="comma-separated counts, e.g. 12,24,48,96")
    parser.add_argument("--rows", help="a JSON-lines file that keeps finished rows (resume)")
    args = parser.parse_args(argv)
    substeps = QUICK_SUBSTEPS if args.quick else SUBSTEPS
    if args.substeps:
        substeps = tuple(int(n) for n in args.substeps.split(","))
        if not substeps or min(substeps) < 1:
            raise SystemExit(f"--substeps wants positive counts, got {args.substeps!r}")
    load0 = os.getloadavg()
    store = Rows(args.rows)
    sag = sag_rows(substeps, store) if args.only in (None, "sag") else []
    cant = cantilever_rows(substeps, store) if args.only in (None, "cantilever") else []
    motion = motion_rows(substeps, store) if args.only in (None, "motion") else []
    visc = viscosity_rows(substeps, store) if args.only in (None, "viscosity") else []
    cost = cost_rows(substeps) if args.only in (None, "cost") else []
    text = render(sag, cant, motion, visc, cost, substeps)
    print(text)
    if args.only:
        return
    flag = (f" --substeps {args.substeps}" if args.substeps
            else " --quick" if args.quick else "")
    kept = (f" --rows {args.rows}`; rows kept in that file by an earlier run of the command are "
            "reused, the cost table is measured by each run" if args.rows else "`")
    load1 = os.getloadavg()
    header = (f"Measured {date.today().isoformat()} on {machine()} ({versions()}), "
              f"`python -m bench.fidelity{flag}{kept}; load average (1 min) {load0[0]:.2f} "
              f"before and {load1[0]:.2f} after.\n\n")
    write_section("BENCHMARKS.md", "Fidelity", header + text)


if __name__ == "__main__":
    main()
