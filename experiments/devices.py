"""JAX and device set-up of the app, done once at start-up before any JAX operation runs:
the persistent compilation cache and the libraries' log levels (`setup_jax`), the CPU split
into several XLA devices (`split_cpu`), joining a multi-host run and choosing the devices
populations use (`setup_devices`), and the backend's description for a run's summary.

Kept apart from the run itself because all of it is process-wide state that must be set
before JAX starts a backend, whatever the run (an ordinary one or a reproduction).
"""

from __future__ import annotations

import logging
import os

__all__ = ["backend_description", "setup_devices", "setup_jax", "split_cpu"]

log = logging.getLogger("experiments")


def setup_jax(cache: str | None) -> None:
    """Point JAX's persistent compilation cache at `cache` (None: leave it off), for every
    program: a run compiles dozens that take under JAX's default second each (the GAs' ask
    and tell, the metrics, the export), and a second run of the same shapes would compile
    them all again (docs/app.md, `compile_cache`)."""
    import jax

    if cache:
        path = os.path.abspath(os.path.expanduser(cache))
        os.makedirs(path, exist_ok=True)
        jax.config.update("jax_compilation_cache_dir", path)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    for name in ("absl", "orbax", "jax._src.xla_bridge"):
        logging.getLogger(name).setLevel(logging.WARNING)


def split_cpu(count) -> None:
    """Make the CPU backend `count` XLA devices (`devices.cpu_devices`); None: leave it.

    Must run before JAX starts a backend (the app's start-up does); raises `ValueError`
    for a bad count or once a backend exists with another count."""
    import jax

    from softjax.coevo import schemes

    if count is None:
        return
    schemes.check_positive_int("devices.cpu_devices", count)
    try:
        jax.config.update("jax_num_cpu_devices", count)
    except RuntimeError as e:
        have = len(jax.devices("cpu"))
        if have != count:
            raise ValueError(f"devices.cpu_devices={count}: JAX already started its CPU "
                             f"backend with {have} device(s); set it before any JAX "
                             f"operation runs") from e


def setup_devices(devices) -> None:
    """Split the CPU if asked, join a multi-host run if asked, then choose the devices
    populations use."""
    import jax

    from softjax import sharding

    split_cpu(devices.cpu_devices)
    if devices.distributed:
        sharding.initialize_distributed(devices.coordinator_address, devices.num_processes,
                                        devices.process_id)
    if devices.cpu_devices is not None and jax.default_backend() != "cpu":
        raise ValueError(f"devices.cpu_devices={devices.cpu_devices} splits a CPU backend, "
                         f"but the default backend is {jax.default_backend()!r}; leave it "
                         f"null there")
    used = sharding.use_devices(devices.count)
    if len(used) > 1:
        log.info("populations are spread over %d %s devices", len(used), used[0].platform)


def backend_description() -> str:
    """The default backend, its first device's kind and JAX's version (a summary's
    `machine.backend`)."""
    import jax

    return f"{jax.default_backend()} ({jax.devices()[0].device_kind}), jax {jax.__version__}"
