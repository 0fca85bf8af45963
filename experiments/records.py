"""A run folder's records of how it was run: `config.yaml` (what a resume starts from),
`invocations.yaml` (each invocation's time and overrides), a copy of Hydra's `.hydra/`, and
`main.log`; and the app's entry guard, which removes Hydra's folder of a failed start.

A run's folder is known only once its config is (a resume finds it, and writes to it only
once its checkpoint is found compatible), so the log lines of the start are held in memory
until then. What that takes lives in a `RunRecords`, created by each invocation of the app
(`experiments.main.run`) and handed to whatever writes a run folder's records
(`experiments.reproductions`), instead of in module globals.
"""

from __future__ import annotations

import datetime
import logging
import logging.handlers
import os
import shutil
from pathlib import Path

from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from experiments.resume import command_line_overrides, hydra_output_dir

__all__ = ["RunRecords", "guarded"]

log = logging.getLogger("experiments")

_RECORDS_ONLY = {".hydra", "main.log"}
_LOG_FORMAT = "[%(asctime)s][%(name)s][%(levelname)s] - %(message)s"


class RunRecords:
    """One invocation's records in its run folders.

    It holds this process's log lines in memory (`hold`) until `log_to` names the run's
    folder, and remembers the folders whose invocation it has recorded, so that each gets
    one `invocations.yaml` entry and one log file however often its config is written.

    Args:
        hold: hold the log lines from now on (a resume: see `hold`).
    """

    def __init__(self, hold: bool = False):
        self._held: logging.handlers.MemoryHandler | None = None
        self._recorded: set[str] = set()
        if hold:
            self.hold()

    def hold(self) -> None:
        """Keep this process's log lines in memory until `log_to` names the run's folder (a
        resume: the run folder is known only after the config, and is written to only once
        its checkpoint is found compatible)."""
        if self._held is None:
            self._held = logging.handlers.MemoryHandler(capacity=10_000,
                                                        flushLevel=logging.CRITICAL + 1)
            logging.getLogger().addHandler(self._held)

    def log_to(self, run_dir: Path) -> None:
        """Also log to `run_dir/main.log` (appending) when it is not Hydra's own folder, the
        lines held since `hold` first: a resumed run's log lands beside its earlier one.
        In Hydra's own folder, whose `main.log` Hydra writes, the held lines are let go."""
        hydra_dir = hydra_output_dir()
        if hydra_dir is None or os.path.realpath(hydra_dir) == os.path.realpath(run_dir):
            self._release()
            return
        run_dir.mkdir(parents=True, exist_ok=True)
        handler = logging.FileHandler(run_dir / "main.log")
        handler.setFormatter(logging.Formatter(_LOG_FORMAT))
        self._release(handler)
        logging.getLogger().addHandler(handler)

    def _release(self, target: logging.Handler | None = None) -> None:
        """Stop holding; the held lines go to `target` (None: nowhere)."""
        if self._held is None:
            return
        logging.getLogger().removeHandler(self._held)
        if target is not None:
            self._held.setTarget(target)
            self._held.flush()
        self._held = None

    def write_config(self, cfg: DictConfig, run_dir: Path, log_here: bool = False) -> None:
        """`config.yaml` (resolved: what this run uses, and what a resume starts from), one
        entry per invocation in `invocations.yaml` (time and command-line overrides), and,
        when the run folder is not Hydra's, a copy of the first invocation's `.hydra/` and,
        with `log_here`, this process's log appended to its `main.log` (`log_to`).

        Called once the run is known to go ahead (its checkpoint checked), so that a refused
        resume leaves the folder as it was."""
        import yaml

        from experiments import outputs

        run_dir.mkdir(parents=True, exist_ok=True)
        outputs.write_text(run_dir / "config.yaml", OmegaConf.to_yaml(cfg, resolve=True))
        key = os.path.realpath(run_dir)
        if key not in self._recorded:
            self._recorded.add(key)
            if log_here:
                self.log_to(run_dir)
            entry = {"time": datetime.datetime.now().isoformat(timespec="seconds"),
                     "resume": bool(cfg.resume), "overrides": command_line_overrides()}
            with open(run_dir / "invocations.yaml", "a") as f:
                f.write(yaml.safe_dump([entry], sort_keys=False))
        hydra_dir = hydra_output_dir()
        if hydra_dir is not None and os.path.realpath(hydra_dir) != os.path.realpath(run_dir):
            subdir = HydraConfig.get().output_subdir
            source = hydra_dir / subdir if subdir else None
            if source is not None and source.is_dir() and not (run_dir / ".hydra").exists():
                shutil.copytree(source, run_dir / ".hydra")


def _drop_bare_folder(folder: Path | None) -> None:
    """Remove Hydra's folder of this invocation when it holds nothing but Hydra's records
    (a failed start, or a resume whose run lives elsewhere)."""
    if folder is None or not folder.is_dir():
        return
    if {p.name for p in folder.iterdir()} <= _RECORDS_ONLY:
        shutil.rmtree(folder, ignore_errors=True)


def guarded(fn, cfg: DictConfig):
    """Run `fn(cfg)` as the app's entry point.

    A `ValueError` (a bad value, folder or checkpoint: the app's and the library's
    validation errors) is logged as its message alone and exits with status 2;
    `SOFTJAX_TRACEBACK=1` re-raises it with the traceback instead. Either way, Hydra's
    folder of this invocation is removed if it holds nothing but Hydra's own records.
    """
    hydra_dir = hydra_output_dir()
    try:
        return fn(cfg)
    except ValueError as error:
        if os.environ.get("SOFTJAX_TRACEBACK"):
            raise
        log.error("%s", error)
        log.error("(set SOFTJAX_TRACEBACK=1 to see the traceback)")
        raise SystemExit(2) from None
    finally:
        _drop_bare_folder(hydra_dir)
