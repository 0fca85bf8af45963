"""The Hydra app: `python -m experiments.main [scheme=...] [preset=...] [key=value ...]`.

It composes the structured config (`experiments.config`), sets up JAX and the devices
(`experiments.devices`), finds the run folder and, for a resume, the config it runs with
(`experiments.resume`), builds the scheme's plain library Config once, and hands the run to
`experiments.runner` (checkpoints, metrics, progress and, at the end, plots and the export of
the best individual). `experiment=...` runs one of the paper's reproductions instead
(`experiments.reproductions`). Each invocation's run-folder records (config, invocations,
log) go through one `experiments.records.RunRecords`.

Run folder (Hydra's, or `run_dir=`)::

    config.yaml  .hydra/  main.log
    metrics.jsonl  metrics.csv  summary.json  fitness.png  [materials.png]
    checkpoints/<generation>/{state,fingerprint}
    best/{best.json, genome.txt, body.stl, rollout.gif, paraview/rollout.pvd + *.vtu}
"""

from __future__ import annotations

import logging

import hydra
from omegaconf import DictConfig

from experiments import config as app_config
from experiments import devices, resume, runner
from experiments.records import RunRecords, guarded

app_config.register()

__all__ = ["main", "run"]

log = logging.getLogger("experiments")


def run(cfg: DictConfig):
    """Run what `cfg` asks for; returns the best fitness of the run (for sweepers).

    With resume=true the run folder's own `config.yaml` is the config, and only what this
    command line states explicitly changes it (`resume.resumed_config`).
    """
    import jax

    # A resume holds its log lines for the run's own main.log, once it is known and compatible.
    records = RunRecords(hold=cfg.resume)
    devices.setup_jax(cfg.compile_cache)
    devices.setup_devices(cfg.devices)
    from experiments import registry

    if cfg.experiment.name not in registry.NAMES:
        raise ValueError(f"experiment.name={cfg.experiment.name!r} is not one of "
                         f"{registry.NAMES}")
    run_dir = resume.resolve_run_dir(cfg)
    if cfg.resume:
        cfg = resume.resumed_config(cfg, run_dir)
    if cfg.experiment.name != app_config.ORDINARY_RUN:
        return registry.EXPERIMENTS[cfg.experiment.name].start(cfg, run_dir, records)
    name = cfg.scheme.name
    entry, library = app_config.library_config(cfg)
    job = runner.Job(name, entry, library, int(cfg.seed), run_dir, cfg)
    log.info("%s (preset %s, seed %d) -> %s", name, cfg.preset.name, cfg.seed, run_dir)
    prepared = runner.prepare(job, cfg.resume, must_exist=cfg.resume)
    if jax.process_index() == 0:
        records.write_config(cfg, run_dir, log_here=True)
    summary = runner.evolve(job, cfg.resume, prepared)
    return summary["best_fitness"]


@hydra.main(version_base="1.3", config_path="conf", config_name="config")
def main(cfg: DictConfig):
    return guarded(run, cfg)


if __name__ == "__main__":
    main()
