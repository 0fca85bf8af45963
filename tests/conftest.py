"""What the test modules share: one JAX compilation cache for the whole session.

Most of the suite's time is XLA compilation, and many tests compile the same program (the
same solver on the same scene) from different Python functions, in either xdist worker or
in a subprocess of the app. With one persistent cache for the session, created empty (the
suite stays a cold run: nothing is kept from an earlier session unless
`SOFTJAX_TEST_JAX_CACHE` names a folder to keep), each program compiles once. Under
`--dist loadgroup` the tests that share an expensive fixture (`xdist_group` marks) also run
in one worker, so that fixture is built once, not once per worker.
"""

from __future__ import annotations

import os
from pathlib import Path

import jax
import pytest


def session_cache_dir(tmp_path_factory) -> Path:
    """The session's JAX compilation cache: shared by the xdist workers (it lies in the
    session's temp root, above each worker's own folder) and by the app's subprocesses."""
    kept = os.environ.get("SOFTJAX_TEST_JAX_CACHE")
    if kept:
        return Path(kept)
    base = tmp_path_factory.getbasetemp()
    root = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base
    return root / "jax_cache"


@pytest.fixture(scope="session", autouse=True)
def compile_cache(tmp_path_factory) -> Path:
    """Every compilation of the session goes through one persistent cache (module
    docstring); returns its folder, which the app's subprocesses are given too."""
    path = session_cache_dir(tmp_path_factory)
    path.mkdir(parents=True, exist_ok=True)
    if os.environ.get("SOFTJAX_TEST_NO_CACHE") == "1":  # to measure what the cache saves
        return path
    jax.config.update("jax_compilation_cache_dir", str(path))
    # every program, as the app caches them (`experiments.devices.setup_jax`), so that the
    # app's subprocesses run as a user's second run does (the suite's own time is the same
    # either way: docs/performance.md, "Compile time")
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    return path


# Expensive module-scoped fixtures, each built once per worker that uses it: the tests that
# use one share an xdist group (run in one worker under `--dist loadgroup`, pyproject.toml).
SHARED_FIXTURES = {
    "runs": "scheme_runs",  # tests/test_schemes.py: each scheme's tiny seeded run
    "gait_material_smoke": "scheme_runs",
    "smoke_run": "app_smoke",  # tests/test_app.py: the app's three smoke runs
    "two_devices": "two_devices",  # tests/test_sharding.py: a subprocess on two devices
}


def pytest_collection_modifyitems(config, items):
    for item in items:
        groups = {SHARED_FIXTURES[f] for f in getattr(item, "fixturenames", ())
                  if f in SHARED_FIXTURES}
        if len(groups) > 1:
            raise pytest.UsageError(f"{item.nodeid} uses fixtures of two xdist groups "
                                    f"{sorted(groups)}; give them one group")
        for group in groups:
            item.add_marker(pytest.mark.xdist_group(group))
