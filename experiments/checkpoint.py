"""Checkpoints of a whole run (orbax) and a clean stop on SIGINT/SIGTERM.

A checkpoint is one step folder of an `orbax.checkpoint.CheckpointManager` under
`<run>/checkpoints/<generation>/` with two items: `state`, the scheme's state pytree
(populations, fitness, key data, generation counter, schedule position), saved with
`StandardSave` and restored into the abstract target of the scheme's `init`; and
`fingerprint`, the JSON from `experiments.config.fingerprint` (scheme, seed, library config,
state shapes). Orbax writes a step into a temporary folder and renames it when complete, so
a process killed while saving leaves the previous checkpoints intact and no half-written
one that `latest_step` would return.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import threading
from pathlib import Path

import jax
import orbax.checkpoint as ocp

from experiments import config as app_config

__all__ = ["Checkpointer", "CorruptCheckpoint", "GracefulStop", "IncompatibleCheckpoint",
           "abstract_state", "experiment_of", "find_resumable", "holds_checkpoint"]

log = logging.getLogger(__name__)


class IncompatibleCheckpoint(ValueError):
    """A checkpoint that does not belong to this config; nothing was changed."""


class CorruptCheckpoint(ValueError):
    """A checkpoint whose files cannot be read (a truncated or garbled file).

    Attributes:
        path: the file or folder that failed.
        cause: the underlying exception.
        reason: one line: the exception's type and first line of its message.
    """

    def __init__(self, path, cause: BaseException, what: str = "unreadable checkpoint"):
        self.path, self.cause = Path(path), cause
        first = (str(cause).strip().splitlines() or [""])[0][:300]
        self.reason = f"{type(cause).__name__}: {first}"
        super().__init__(f"{what}: {self.path} ({self.reason})")


class Checkpointer:
    """Save and restore a run's state and fingerprint under `directory`.

    Args:
        directory: the run's `checkpoints/` folder (created on the first save).
        keep: how many of the latest checkpoints to keep.
    """

    def __init__(self, directory, keep: int = 3):
        if not isinstance(keep, int) or keep < 1:
            raise ValueError(f"checkpoint.keep must be a positive int, got {keep!r}")
        self.directory = Path(directory).absolute()
        self.keep = keep
        self._manager = None

    @property
    def manager(self) -> ocp.CheckpointManager:
        if self._manager is None:
            options = ocp.CheckpointManagerOptions(max_to_keep=self.keep, create=True,
                                                   enable_async_checkpointing=False)
            self._manager = ocp.CheckpointManager(self.directory, options=options)
        return self._manager

    def latest_step(self) -> int | None:
        """The generation of the newest complete checkpoint, or None."""
        if not self.directory.is_dir():
            return None
        return self.manager.latest_step()

    def all_steps(self) -> list[int]:
        """The generations of every complete checkpoint, newest first."""
        if not self.directory.is_dir():
            return []
        return sorted(self.manager.all_steps(), reverse=True)

    def fingerprint(self, step: int) -> dict:
        """The fingerprint saved with `step`.

        Raises:
            CorruptCheckpoint: it cannot be read (the message names the folder).
        """
        try:
            restored = self.manager.restore(
                step, args=ocp.args.Composite(fingerprint=ocp.args.JsonRestore()))
            return dict(restored["fingerprint"])
        except Exception as error:  # noqa: BLE001 -- orbax/JSON/tensorstore: all unreadable
            raise CorruptCheckpoint(self.step_dir(step) / "fingerprint", error) from error

    def step_dir(self, step: int) -> Path:
        return self.directory / str(step)

    def set_aside(self, step: int) -> Path:
        """Move an unreadable step folder out of the way (`<run>/checkpoints_corrupt/`),
        never deleting it, so that the next save of that generation can be written."""
        target = self.directory.parent / "checkpoints_corrupt" / str(step)
        n = 1
        while target.exists():
            target = target.with_name(f"{step}.{n}")
            n += 1
        target.parent.mkdir(parents=True, exist_ok=True)
        self.close()  # the manager caches its step list
        os.replace(self.step_dir(step), target)
        return target

    def check_compatible(self, step: int, current: dict) -> None:
        """Raise `IncompatibleCheckpoint` naming every difference from `current`."""
        saved = self.fingerprint(step)
        diffs = app_config.fingerprint_differences(saved, current)
        if diffs:
            listing = "\n  ".join(diffs)
            raise IncompatibleCheckpoint(
                f"the checkpoint at generation {step} in {self.directory} does not match "
                f"this config:\n  {listing}\nNothing was changed. Resume with the run's "
                f"own config (its config.yaml), or start a new run (resume=false).")

    def restore(self, step: int, abstract_state):
        """The state saved at `step`, restored into `abstract_state`'s structure.

        Raises:
            CorruptCheckpoint: its files cannot be read.
        """
        try:
            restored = self.manager.restore(
                step, args=ocp.args.Composite(state=ocp.args.StandardRestore(abstract_state)))
        except Exception as error:  # noqa: BLE001 -- orbax/tensorstore: all unreadable
            raise CorruptCheckpoint(self.step_dir(step) / "state", error) from error
        return restored["state"]

    def restore_latest(self, abstract_state, fingerprint: dict):
        """`(step, state)` of the newest checkpoint that reads, or `(None, None)` if there
        is none; unreadable newer ones are set aside (`set_aside`) with a warning.

        Raises:
            IncompatibleCheckpoint: the newest readable checkpoint has another config.
            CorruptCheckpoint: there are checkpoints and none of them reads.
        """
        last_error = None
        for step in self.all_steps():
            try:
                self.check_compatible(step, fingerprint)
                return step, self.restore(step, abstract_state)
            except CorruptCheckpoint as error:
                last_error = error
                moved = self.set_aside(step)
                log.warning("the checkpoint at generation %d is unreadable (%s); moved it to "
                            "%s and trying the previous one", step, error.reason, moved)
        if last_error is not None:
            raise CorruptCheckpoint(self.directory, last_error.cause,
                                    "no checkpoint of this run could be read")
        return None, None

    def save(self, step: int, state, fingerprint: dict) -> None:
        """Save synchronously (the state is small); an existing step is left as it is."""
        if step in self.manager.all_steps():
            return
        self.manager.save(step, args=ocp.args.Composite(
            state=ocp.args.StandardSave(jax.tree.map(_savable, state)),
            fingerprint=ocp.args.JsonSave(fingerprint)))
        self.manager.wait_until_finished()

    def close(self) -> None:
        if self._manager is not None:
            self._manager.close()
            self._manager = None


def _savable(x):
    """Host copies of arrays this process holds whole; arrays sharded over several hosts
    (a multi-host run) stay global `jax.Array`s, which orbax writes collectively."""
    if isinstance(x, jax.Array) and not x.is_fully_addressable:
        return x
    return jax.device_get(x)


def abstract_state(init, key, config):
    """`(ShapeDtypeStructs, state)` of `init(key, config)`, the target a checkpoint is
    restored into.

    `init` is called for real, not traced with `jax.eval_shape`: the gait schemes build
    their body on the host and cache it (`functools.lru_cache`), and tracing `init` would
    cache a body made of tracers.
    """
    state = init(key, config)
    return jax.tree.map(ocp.utils.to_shape_dtype_struct, state), state


class GracefulStop:
    """Turn SIGINT and SIGTERM into a flag that the generation loop polls.

    The loop then saves a checkpoint and returns normally. A second signal of the same kind
    while stopping raises KeyboardInterrupt (the user insists). Handlers can only be set in
    the main thread; elsewhere (a launcher's worker thread) this does nothing.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.signal: str | None = None
        self._previous = {}

    def _handle(self, signum, frame):
        if self.signal is not None:
            raise KeyboardInterrupt
        self.signal = signal.Signals(signum).name
        log.warning("%s received: stopping after this generation (checkpoint, then exit)",
                    self.signal)

    @property
    def requested(self) -> bool:
        return self.signal is not None

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for s in self.SIGNALS:
                self._previous[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc):
        for s, handler in self._previous.items():
            with contextlib.suppress(ValueError, TypeError):
                signal.signal(s, handler)
        self._previous = {}
        return False


def holds_checkpoint(folder, experiment: str = app_config.ORDINARY_RUN) -> bool:
    """Whether `folder` holds a complete checkpoint of a run of this kind: an ordinary run's
    own `checkpoints/`; a reproduction's own or one of its sub-runs' (`runs/*/checkpoints`).
    """
    folder = Path(folder)
    candidates = [folder / "checkpoints"]
    if experiment != app_config.ORDINARY_RUN:
        candidates += sorted(folder.glob("runs/*/checkpoints"))
    return any(c.is_dir() and Checkpointer(c).latest_step() is not None for c in candidates)


def find_resumable(root, group: str, experiment: str = app_config.ORDINARY_RUN,
                   exclude=None) -> Path | None:
    """The most recently started run folder under `root/group/` that holds a checkpoint of
    a run of kind `experiment` (its `config.yaml` says so, where it has one).

    Run folders are named by their start time (`%Y-%m-%d_%H-%M-%S`), so the largest name is
    the latest start; `exclude` (this invocation's own fresh folder) is skipped.
    """
    base = Path(root) / group
    if not base.is_dir():
        return None
    exclude = None if exclude is None else os.path.realpath(exclude)
    candidates = [p for p in base.iterdir() if p.is_dir() and os.path.realpath(p) != exclude
                  and experiment_of(p) in (None, experiment) and holds_checkpoint(p, experiment)]
    return max(candidates, key=lambda p: p.name) if candidates else None


def experiment_of(folder) -> str | None:
    """The experiment name in `folder/config.yaml`: which kind of run the folder holds
    (None: no readable config, as in a folder of an older version)."""
    import yaml

    try:
        saved = yaml.safe_load((Path(folder) / "config.yaml").read_text())
        return str(saved["experiment"]["name"])
    except Exception:  # noqa: BLE001 -- missing, unreadable or older config: kind unknown
        return None
