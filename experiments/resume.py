"""Where a run's outputs go, and what a resume runs with.

`resolve_run_dir` finds the folder an invocation writes to (Hydra's, `run_dir=`, or with
`resume=true` the most recent checkpointed run of the same kind); `resumed_config` merges a
resumed run's own `config.yaml` with only what the resuming command line states, pinning a
`sim.*` default to the value the checkpoint was made with. Kept apart from the evolution
(`experiments.runner`) because it runs before any state exists, and decides which run that is.
"""

from __future__ import annotations

import logging
from pathlib import Path

from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, ListConfig, OmegaConf

from experiments import config as app_config

__all__ = ["command_line_overrides", "hydra_output_dir", "resolve_run_dir", "resumed_config",
           "run_config",
           "run_group", "saved_config"]

log = logging.getLogger("experiments")


def hydra_output_dir() -> Path | None:
    """Hydra's output folder of this job, or None outside a Hydra app."""
    if HydraConfig.initialized():
        return Path(HydraConfig.get().runtime.output_dir)
    return None


def run_group(cfg: DictConfig) -> str:
    """The folder under `outputs_root` that a run of this config lives in: the scheme's
    name for an ordinary run, the experiment's for a reproduction (the same rule as
    `hydra.run.dir`, through the `softjax_group` resolver)."""
    return app_config.run_group(cfg.experiment.name, cfg.scheme.name)


def saved_config(run_dir: Path) -> DictConfig | None:
    """The run folder's own `config.yaml`, or None when it has none.

    Raises:
        ValueError: the file exists but is not a YAML mapping (it names the file).
    """
    path = Path(run_dir) / "config.yaml"
    if not path.is_file():
        return None
    try:
        saved = OmegaConf.load(path)
    except Exception as error:  # noqa: BLE001 -- any parse error, named with its file
        raise ValueError(f"{path} does not parse as YAML ({type(error).__name__}: "
                         f"{str(error).splitlines()[0]}); fix it or restore it from "
                         f"{Path(run_dir) / '.hydra' / 'config.yaml'}") from error
    if not isinstance(saved, DictConfig):
        raise ValueError(f"{path} holds a {type(saved).__name__}, not the run's config mapping")
    return saved


def resolve_run_dir(cfg: DictConfig) -> Path:
    """The folder this invocation writes to (see `AppConfig.run_dir`).

    Raises:
        ValueError: resume=true but the folder does not exist, holds no checkpoint of this
            kind of run, or no checkpointed run to resume was found.
    """
    from experiments.checkpoint import experiment_of, find_resumable, holds_checkpoint

    hydra_dir = hydra_output_dir()
    experiment = cfg.experiment.name
    if cfg.run_dir:
        path = Path(cfg.run_dir)
        if cfg.resume:
            if not path.is_dir():
                raise ValueError(f"resume=true but run_dir={str(path)!r} does not exist")
            if not holds_checkpoint(path, experiment=experiment_of(path) or experiment):
                raise ValueError(f"resume=true but run_dir={str(path)!r} holds no checkpoint "
                                 f"(no checkpoints/ folder with a complete step)")
        return path
    if hydra_dir is None:
        raise ValueError("outside a Hydra app, give run_dir")
    if not cfg.resume or holds_checkpoint(hydra_dir, experiment=experiment):
        return hydra_dir
    group = run_group(cfg)
    found = find_resumable(cfg.outputs_root, group, experiment, exclude=hydra_dir)
    if found is None:
        what = "run" if experiment == app_config.ORDINARY_RUN else f"experiment={experiment} run"
        raise ValueError(f"resume=true but no {what} with a checkpoint under "
                         f"{str(Path(cfg.outputs_root) / group)!r}; give run_dir=PATH")
    log.info("resuming the most recent %s run: %s", group, found)
    return found


# Keys a resume's command line may give without changing the run: where it is and how.
_INVOCATION_KEYS = ("resume", "run_dir")


def command_line_overrides() -> list[str]:
    """This invocation's explicit overrides (`key=value`, `group=option`), Hydra's own
    (`hydra.*`) left out; empty outside a Hydra app."""
    if not HydraConfig.initialized():
        return []
    return [o for o in HydraConfig.get().overrides.task if not o.lstrip("+~").startswith("hydra")]


def resumed_config(cfg: DictConfig, run_dir: Path,
                   overrides: list[str] | None = None) -> DictConfig:
    """The config a resume runs with: the run folder's `config.yaml` (so its own scheme,
    preset and overrides, and any edit made to the file), with only the values this command
    line states (`overrides`; default: the invocation's) taken from the composed `cfg`.

    A group override (`scheme=...`, `preset=...`) that names the run's own choice changes
    nothing; another choice takes that whole node from `cfg` (`preset=` also the scheme
    node it sets). The checkpoint's fingerprint then decides whether the result may continue
    the run (`experiments.runner.prepare`): a changed run length extends it, anything else
    is refused with the differences. A folder without `config.yaml` (an
    older run) resumes with `cfg` as composed.

    Raises:
        ValueError: the saved config is not a mapping, or it is another kind of run (an
            experiment's folder for an ordinary run, or the other way round).
    """
    from hydra.core.override_parser.overrides_parser import OverridesParser

    saved = saved_config(run_dir)
    if saved is None:
        log.warning("%s has no config.yaml: resuming with this command line's config",
                    run_dir)
        return cfg
    overrides = command_line_overrides() if overrides is None else overrides
    parsed = OverridesParser.create().parse_overrides(overrides)
    choices = set(HydraConfig.get().runtime.choices) if HydraConfig.initialized() else \
        {"scheme", "preset", "mesh", "experiment"}
    merged = OmegaConf.to_container(saved, resolve=False)
    for override in parsed:
        key = override.key_or_group
        if key in _INVOCATION_KEYS:
            continue
        keys = [key]
        if key in choices:
            if key in ("scheme", "preset", "experiment") and \
                    OmegaConf.select(cfg, f"{key}.name") == \
                    OmegaConf.select(saved, f"{key}.name"):
                continue  # restating the run's own choice changes nothing
            keys = {"preset": ["preset", "scheme"], "scheme_preset": ["scheme"]}.get(key, [key])
        for k in keys:
            node = OmegaConf.select(cfg, k, throw_on_missing=False)
            value = OmegaConf.to_container(node, resolve=True) \
                if isinstance(node, DictConfig | ListConfig) else node
            _set_path(merged, k, value)
    _pin_sim_defaults(merged, run_dir, {o.key_or_group for o in parsed})
    merged["resume"] = True
    merged["run_dir"] = str(run_dir)
    out = OmegaConf.merge(OmegaConf.structured(app_config.AppConfig), {
        k: v for k, v in merged.items() if k != "scheme"})
    name = merged.get("scheme", {}).get("name")
    if name not in app_config.SCHEME_CONFS:
        raise ValueError(f"{run_dir / 'config.yaml'}: scheme.name={name!r} is not one of "
                         f"{tuple(app_config.SCHEME_CONFS)}")
    try:
        out.scheme = OmegaConf.merge(OmegaConf.structured(app_config.SCHEME_CONFS[name]),
                                     merged["scheme"])
    except Exception as error:  # noqa: BLE001 -- OmegaConf's own message names the key
        raise ValueError(f"{run_dir / 'config.yaml'}: {error}") from error
    saved_experiment = str(OmegaConf.select(saved, "experiment.name",
                                            default=app_config.ORDINARY_RUN))
    if out.experiment.name != saved_experiment:
        raise ValueError(f"{run_dir} holds an experiment={saved_experiment} run, and this "
                         f"command asks for experiment={out.experiment.name}; nothing was "
                         f"changed")
    changed = [o for o in overrides if o.split("=", 1)[0] not in _INVOCATION_KEYS]
    log.info("resuming %s with its config.yaml%s", run_dir,
             f" and {' '.join(changed)}" if changed else "")
    return out


def _checkpointed_sim(run_dir: Path) -> dict | None:
    """The resolved `SimConfig` fields of the newest readable checkpoint of the run (or of
    one of an experiment's sub-runs), from its fingerprint; None when there is none."""
    from experiments.checkpoint import Checkpointer, CorruptCheckpoint

    for folder in [run_dir / "checkpoints", *sorted(run_dir.glob("*/checkpoints"))]:
        if not folder.is_dir():
            continue
        ckpt = Checkpointer(folder)
        try:
            step = ckpt.latest_step()
            if step is not None:
                return dict(ckpt.fingerprint(step).get("config", {}).get("sim", {}))
        except CorruptCheckpoint:
            continue
        finally:
            ckpt.close()
    return None


def _pin_sim_defaults(merged: dict, run_dir: Path, stated: set[str]) -> None:
    """A `sim.*` left null in a run's config.yaml means the scheme's default when the run
    started; a resume takes that value from the checkpoint, so that a default changed since
    does not change (or refuse) the run. A field the checkpoint predates takes the value
    that did what the run did (`config.ADDED_FIELDS`). What the command line states stays."""
    sim = merged.get("sim")
    if not isinstance(sim, dict) or "sim" in stated:
        return
    pinned = _checkpointed_sim(run_dir)
    if pinned is None:
        return
    for key, value in sim.items():
        if value is not None or f"sim.{key}" in stated:
            continue
        if key in pinned:
            sim[key] = pinned[key]
        elif f"sim.{key}" in app_config.ADDED_FIELDS:
            sim[key] = app_config.ADDED_FIELDS[f"sim.{key}"]
    # a field added after the run's config.yaml was written is not in it at all
    for added, value in app_config.ADDED_FIELDS.items():
        key = added.removeprefix("sim.")
        if added.startswith("sim.") and key not in sim and key not in pinned \
                and added not in stated:
            sim[key] = value


def run_config(run_dir: Path) -> DictConfig:
    """A finished or stopped run's `config.yaml` with its null `sim.*` (the scheme's defaults
    when it started) pinned as a resume pins them (`_pin_sim_defaults`): what its replays,
    viewers and reports must simulate, so that a default changed since does not change the
    robot they show.

    Raises:
        FileNotFoundError: `run_dir` has no `config.yaml`.
    """
    path = Path(run_dir) / "config.yaml"
    if not path.is_file():
        raise FileNotFoundError(f"{run_dir} has no config.yaml: not a run folder")
    merged = OmegaConf.to_container(OmegaConf.load(path), resolve=False)
    _pin_sim_defaults(merged, Path(run_dir), set())
    return OmegaConf.create(merged)


def _set_path(tree: dict, dotted: str, value) -> None:
    *parents, last = dotted.split(".")
    for p in parents:
        tree = tree.setdefault(p, {})
    tree[last] = value
