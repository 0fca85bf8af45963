"""Structured (dataclass) configs of the app, registered in Hydra's ConfigStore, and the one
place where a composed Hydra config becomes the library's plain config objects.

The scheme nodes mirror the library's `Config` dataclasses field by field (built from
`softjax.coevo.SCHEMES` when the app starts), so every library value is overridable as
`scheme.<field>=...`, an unknown key or a wrong type stops Hydra at start-up, and a field
added to the library appears here without an edit. Three things are taken out of the
scheme nodes and given their own top-level nodes, because they are shared or named apart
in the paper:

* `sim.*`: the simulator settings (`physics.SimConfig`). Each is None unless set, and None
  keeps the scheme's own value (its library `Config().sim`), so `sim.substeps=32` changes one
  setting of whichever scheme runs;
* `mesh.resolution`, `mesh.switches`, `mesh.switch_every`: the caterpillar's resolution
  (gait-muscle's `resolution`, gait-material's `end_resolution`, `num_switches`,
  `resolution_every`); developmental bodies are grown, so setting them there is an error;
* `seed`: the run's one source of randomness.

The library never sees Hydra: `library_config(cfg)` returns the registry entry and its
plain, validated `Config`.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import hashlib
import json
import re
import typing
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, DictConfig, OmegaConf

from softjax import physics
from softjax.coevo import SCHEMES
from softjax.coevo.schedules import RESOLUTIONS

__all__ = ["ADDED_FIELDS", "AppConfig", "CheckpointConf", "DevicesConf", "ExperimentConf",
           "MeshConf", "ORDINARY_RUN", "PresetConf", "ProgressConf", "RenderConf", "Resolution",
           "SCHEME_CONFS", "SimConf", "TABLE1_GRID", "config_dict", "fingerprint",
           "fingerprint_differences", "library_config", "mesh_values", "register", "run_group",
           "scheme_sim"]

Resolution = enum.Enum("Resolution", {name: name for name in RESOLUTIONS})
"""The caterpillar's mesh resolutions as an enum, so that Hydra rejects a misspelt one."""

_SCALARS = (int, float, str, bool)


def _field_type(owner: type, name: str, hint) -> type:
    """The annotation to give Hydra for a library field (scalars and Optional scalars)."""
    if hint in _SCALARS:
        return hint
    args = typing.get_args(hint)
    if type(None) in args and len(args) == 2:
        inner = next(a for a in args if a is not type(None))
        if inner in _SCALARS:
            return inner | None
    raise TypeError(f"{owner.__name__}.{name} has type {hint!r}; the app mirrors only scalar "
                    f"fields (add a node for it in experiments/config.py)")


def _mirror(cls_name: str, library_cls: type, exclude=(), extra=(),
            unset: bool = False) -> type:
    """A Hydra dataclass with the same scalar fields and defaults as `library_cls`; with
    `unset`, every field is Optional and defaults to None instead ("not set here")."""
    hints = typing.get_type_hints(library_cls)
    fields = list(extra)
    for f in dataclasses.fields(library_cls):
        if f.name in exclude:
            continue
        if f.default is dataclasses.MISSING:
            raise TypeError(f"{library_cls.__name__}.{f.name} has no default")
        kind = _field_type(library_cls, f.name, hints[f.name])
        if unset:
            fields.append((f.name, kind | None, dataclasses.field(default=None)))
        else:
            fields.append((f.name, kind, dataclasses.field(default=f.default)))
    return dataclasses.make_dataclass(cls_name, fields)


SimConf = _mirror("SimConf", physics.SimConfig, unset=True)
"""`sim.*`: every field of `physics.SimConfig`, None = the scheme's own value."""


def scheme_sim(name: str, sim) -> physics.SimConfig:
    """Scheme `name`'s default `SimConfig` with the `sim.*` values that are set (not None).

    Raises:
        ValueError: a value the SimConfig rejects (its message names the field).
    """
    base = SCHEMES[name].Config().sim
    values = sim if isinstance(sim, dict) else OmegaConf.to_container(sim, resolve=True)
    return dataclasses.replace(base, **{k: v for k, v in values.items() if v is not None})


def _scheme_conf(name: str) -> type:
    library_cls = SCHEMES[name].Config
    exclude = set(SCHEMES[name].mesh_fields.values()) | {"sim"}
    camel = "".join(part.title() for part in name.split("_"))
    return _mirror(f"{camel}Conf", library_cls, exclude,
                   extra=[("name", str, dataclasses.field(default=name))])


SCHEME_CONFS = {name: _scheme_conf(name) for name in SCHEMES}


@dataclasses.dataclass
class MeshConf:
    """The caterpillar's resolution; None keeps the scheme's default (low, no switch).

    Attributes:
        resolution: gait-muscle's mesh, gait-material's end mesh.
        switches: gait-material's number of resolution switches (0, 1, 2 or 4 in Table 1).
        switch_every: generations between switches (the paper's 30).
    """

    resolution: Resolution | None = None
    switches: int | None = None
    switch_every: int | None = None


@dataclasses.dataclass
class PresetConf:
    """Which size preset was chosen (smoke, quick, paper); set by the `preset` group."""

    name: str = "quick"


@dataclasses.dataclass
class CheckpointConf:
    """Checkpoints of the whole run state (orbax), in `<run>/checkpoints/`.

    Attributes:
        every: save after every this many generations (0: only at the end and on
            SIGINT/SIGTERM).
        keep: how many of the latest checkpoints to keep.
    """

    every: int = 10
    keep: int = 3


@dataclasses.dataclass
class RenderConf:
    """Export of the best individual: genome text, STL, GIF and ParaView series.

    Attributes:
        enabled: export at all (the genome text and best.json are always written).
        frames: frames in the GIF and in the ParaView series (about; the rollout is sampled
            every `steps // frames` steps).
        steps: length of the rendered rollout in simulator steps; None = the evaluation
            horizon (`scheme.steps`). A longer one shows more of the gait; the fitness
            reported beside it is always that of the evaluation horizon.
        fps: GIF frames per second.
        width, height: GIF size in pixels.
        paraview: write the `.vtu` frames and the `.pvd` collection.
    """

    enabled: bool = True
    frames: int = 50
    steps: int | None = None
    fps: int = 12
    width: int = 480
    height: int = 300
    paraview: bool = True


@dataclasses.dataclass
class ProgressConf:
    """Progress display. bar: None = a tqdm bar when stderr is a terminal, log lines
    otherwise; True or False force one or the other."""

    bar: bool | None = None


@dataclasses.dataclass
class DevicesConf:
    """Where populations are evaluated (`softjax.sharding`).

    Attributes:
        count: spread each population over the first `count` of `jax.devices()`; None =
            all of them (one on a laptop CPU: nothing changes).
        distributed: call `jax.distributed.initialize()` first, to join a multi-host run
            (one process per host, e.g. one SLURM task per node); `jax.devices()` then
            lists every host's devices.
        coordinator_address, num_processes, process_id: passed to
            `jax.distributed.initialize`; None = detected from the cluster (SLURM, ...).
        cpu_devices: on a CPU, split the host into this many XLA devices, which run their
            shares of a population side by side (XLA runs the solver on about one core per
            device); whether it pays depends on the bodies each device gets (README, "Scale
            out": 2.2x a generation for the developmental quick run on 2 cores, no gain for
            gait-material's 12 caterpillars). Results agree with one device to float32
            precision, not bit for bit, so a run resumed with another value may evolve
            differently. None = one device. CPU backends only: with a GPU it raises.
    """

    count: int | None = None
    distributed: bool = False
    coordinator_address: str | None = None
    num_processes: int | None = None
    process_id: int | None = None
    cpu_devices: int | None = None


ORDINARY_RUN = "none"
"""The `experiment.name` of an ordinary run; the reproductions' are `experiments.registry`'s."""
TABLE1_GRID = ["low:0", "medlow:0", "medlow:1", "med:0", "med:1", "med:2", "max:0", "max:4"]


@dataclasses.dataclass
class ExperimentConf:
    """A reproduction of one of the paper's tables or figures (`experiment=` group).

    Attributes:
        name: none (one ordinary run), resolution_scaling (Table 1), dev_iterations
            (Fig. 14) or dev_trajectory (Fig. 17).
        grid: resolution_scaling's runs as "end_mesh:switches" (Table 1's rows).
        iterations: dev_iterations' growth iteration counts (the paper's 20, 40, 100).
        trajectory_iterations: dev_trajectory's last developmental stage; None = 1.75 x the
            iteration limit (Fig. 17 runs from 1 to about 35 for a limit of 20).
        trajectory_max_tets: dev_trajectory's capacity for the stages; None = the scheme's
            `max_tets`. A larger one gives the stages past the limit room to grow (a body
            that filled the scheme's capacity at the limit is then grown further than it
            was evolved; the report says which).
        source_run: dev_trajectory: take the best grammar of this earlier developmental run
            folder (its summary.json) instead of evolving one.
        export_best: also render the best of every sub-run (GIF, STL, ParaView).
    """

    name: str = ORDINARY_RUN
    grid: list[str] = dataclasses.field(default_factory=lambda: list(TABLE1_GRID))
    iterations: list[int] = dataclasses.field(default_factory=lambda: [20, 40, 100])
    trajectory_iterations: int | None = None
    trajectory_max_tets: int | None = None
    source_run: str | None = None
    export_best: bool = False


@dataclasses.dataclass
class AppConfig:
    """The root of the app's config (see docs/app.md, "Config reference").

    Attributes:
        scheme: the scheme's node (`scheme=` group), mirroring its library Config.
        seed: the run's seed (`jax.random.key(seed)`).
        resume: continue a run from its latest checkpoint (see `run_dir`).
        run_dir: where the run's outputs go; None = Hydra's run folder. With resume=true and
            no run_dir: Hydra's folder if it holds a checkpoint (a re-launched sweep), else
            the most recently started run of the same scheme under `outputs_root`.
        outputs_root: the root of Hydra's run folders.
        compile_cache: JAX's persistent compilation cache folder (None: off); it makes a
            second run with the same shapes start in seconds.
    """

    scheme: Any = MISSING
    sim: SimConf = dataclasses.field(default_factory=SimConf)  # type: ignore[valid-type]
    mesh: MeshConf = dataclasses.field(default_factory=MeshConf)
    preset: PresetConf = dataclasses.field(default_factory=PresetConf)
    seed: int = 0
    resume: bool = False
    run_dir: str | None = None
    outputs_root: str = "outputs"
    compile_cache: str | None = "~/.cache/softjax/jax"
    checkpoint: CheckpointConf = dataclasses.field(default_factory=CheckpointConf)
    render: RenderConf = dataclasses.field(default_factory=RenderConf)
    progress: ProgressConf = dataclasses.field(default_factory=ProgressConf)
    experiment: ExperimentConf = dataclasses.field(default_factory=ExperimentConf)
    devices: DevicesConf = dataclasses.field(default_factory=DevicesConf)


def run_group(experiment: str, scheme: str) -> str:
    """The folder under `outputs_root` holding runs of this kind: the experiment's name for
    a reproduction, else the scheme's (so a resume of one never finds the other)."""
    return scheme if experiment == ORDINARY_RUN else experiment


@functools.cache
def register() -> ConfigStore:
    """Register the schema and the scheme options in Hydra's ConfigStore (once), and the
    `softjax_group` resolver that `hydra.run.dir` uses (`run_group`)."""
    OmegaConf.register_new_resolver("softjax_group", run_group, replace=True)
    store = ConfigStore.instance()
    store.store(name="app_schema", node=AppConfig)
    for name, conf in SCHEME_CONFS.items():
        store.store(group="scheme", name=name, node=conf)
    return store


# -------------------------------------------------------------------- to the library
def mesh_values(name: str, mesh) -> dict:
    """The library fields that `mesh.*` sets for scheme `name` (unset ones omitted).

    Raises:
        ValueError: a mesh value given for a scheme that has no such setting.
    """
    out = {}
    fields = SCHEMES[name].mesh_fields
    for key in ("resolution", "switches", "switch_every"):
        value = mesh[key] if isinstance(mesh, dict | DictConfig) else getattr(mesh, key)
        if value is None:
            continue
        value = value.name if isinstance(value, enum.Enum) else value
        if key not in fields:
            has = ", ".join(f"mesh.{k}" for k in fields) or "no mesh.* setting"
            raise ValueError(f"mesh.{key}={value!r} does not apply to scheme={name} (it has "
                             f"{has}); remove it")
        out[fields[key]] = value
    return out


def library_config(cfg: DictConfig):
    """`(registry entry, library Config)` for a composed app config.

    Raises:
        ValueError: unknown scheme, a mesh value the scheme lacks, or any value the library
            rejects (its message names the field).
    """
    name = cfg.scheme.name
    if name not in SCHEMES:
        raise ValueError(f"scheme.name={name!r} is not one of {tuple(SCHEMES)}")
    values = OmegaConf.to_container(cfg.scheme, resolve=True)
    values.pop("name")
    values.update(mesh_values(name, cfg.mesh))
    values["sim"] = scheme_sim(name, cfg.sim)
    entry = SCHEMES[name]
    try:
        config = entry.Config(**values)
    except ValueError as error:  # name the app's keys, not the library's fields
        message = str(error)
        for app, lib in SCHEMES[name].mesh_fields.items():
            message = re.sub(rf"\b{lib}\b", f"mesh.{app}", message)
        if "resolution" in SCHEMES[name].mesh_fields:
            message = message.replace("end resolution", "end resolution (mesh.resolution)")
        raise ValueError(message) from error
    _check_schedule_fits(name, config)
    return entry, config


def _check_schedule_fits(name: str, config) -> None:
    """A run with a resolution schedule must outlast its last switch."""
    schedule = getattr(config, "schedule", None)
    if schedule is None:
        return
    if schedule.switch_generations and schedule.switch_generations[-1] >= config.generations:
        raise ValueError(
            f"scheme.generations={config.generations} ends before the last resolution switch "
            f"(generation {schedule.switch_generations[-1]} of {schedule.stages}); set "
            f"scheme.generations above it or use fewer mesh.switches")


def config_dict(config) -> dict:
    """A library Config (with its SimConfig) as a JSON-ready dict."""
    return json.loads(json.dumps(dataclasses.asdict(config), default=str))


def fingerprint(name: str, config, seed: int, abstract_state) -> dict:
    """What a checkpoint must agree with to be resumed: the scheme, the seed, the library
    config and the state's structure, shapes and dtypes (JSON)."""
    import jax  # local: keeps `import experiments.config` light for the CLI's start-up

    shapes = {jax.tree_util.keystr(path): [list(leaf.shape), str(leaf.dtype)]
              for path, leaf in jax.tree_util.tree_flatten_with_path(abstract_state)[0]}
    body = {"scheme": name, "seed": int(seed), "config": config_dict(config), "state": shapes}
    digest = hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()[:16]
    return {**body, "digest": digest}


# Config fields added to the library after runs were written, each with the value that
# reproduces what a run did before the field existed. A checkpoint that does not name one
# resumes only while the run keeps that value (which need not stay the field's default).
ADDED_FIELDS = {
    "sim.muscle_radius": 0.0,  # point muscles before it
    "sim.muscle_model": "force",  # force muscles before the contractile model
    "sim.contraction": 0.3,  # read by the contractile model only
    "sim.contraction_radius": 0.05,
    "swap_rule": "paper",  # gait_material: both references exchanged at a swap before it
}


def fingerprint_differences(saved: dict, current: dict) -> list[str]:
    """Human-readable differences that make a checkpoint incompatible (empty: compatible).

    Run-length fields (`Scheme.run_length_fields`) may differ, so a finished run can be extended,
    except developmental `generations` under the linear iteration schedule, which reads it.
    A field the checkpoint does not name is one added to the library since it was written
    (`ADDED_FIELDS`): it is compatible while the run keeps the value that did what the run
    did then. Any other field the checkpoint lacks is a difference.
    """
    diffs = []
    if saved.get("scheme") != current["scheme"]:
        return [f"scheme: checkpoint {saved.get('scheme')!r}, now {current['scheme']!r}"]
    if saved.get("seed") != current["seed"]:
        diffs.append(f"seed: checkpoint {saved.get('seed')}, now {current['seed']}")
    free = set(SCHEMES[current["scheme"]].run_length_fields)
    if current["config"].get("iteration_schedule") == "linear":
        free.discard("generations")
    old, new = _flat(saved.get("config", {})), _flat(current["config"])
    for key in sorted(set(old) | set(new)):
        if key in free or old.get(key) == new.get(key):
            continue
        if key not in old and key in ADDED_FIELDS and new.get(key) == ADDED_FIELDS[key]:
            continue  # added since the checkpoint, at the value that kept the old behaviour
        diffs.append(f"{_app_key(current['scheme'], key)}: checkpoint "
                     f"{old.get(key, '(absent)')!r}, now {new.get(key, '(absent)')!r}")
    old_state, new_state = saved.get("state", {}), current["state"]
    for key in sorted(set(old_state) | set(new_state)):
        if old_state.get(key) != new_state.get(key):
            diffs.append(f"state{key}: checkpoint {old_state.get(key, '(absent)')}, "
                         f"now {new_state.get(key, '(absent)')}")
    return diffs


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for key, value in d.items():
        if isinstance(value, dict):
            out.update(_flat(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def _app_key(name: str, library_key: str) -> str:
    """The app's key for a library config key (`sim.dt`, `mesh.resolution`, `scheme.x`)."""
    if library_key.startswith("sim."):
        return library_key
    for app, lib in SCHEMES[name].mesh_fields.items():
        if lib == library_key:
            return f"mesh.{app}"
    return f"scheme.{library_key}"
