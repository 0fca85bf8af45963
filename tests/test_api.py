"""The flat API: `softjax.simulate`, `softjax.grow` and `softjax.evolve`, and the package
docstring's example, run as written."""

import doctest

import jax
import numpy as np
import pytest

import softjax
from softjax import mesh, physics


def test_the_package_example_runs_as_written():
    result = doctest.testmod(softjax, raise_on_error=False, verbose=False)
    assert result.attempted >= 5 and result.failed == 0


def test_flat_names_are_the_sub_packages_functions():
    body = mesh.caterpillar("low")
    a = softjax.simulate(body, physics.Material(), 5)
    b = physics.simulate(body, physics.Material(), 5)
    np.testing.assert_array_equal(np.asarray(a.positions), np.asarray(b.positions))
    grown = softjax.grow(softjax.lsystem.TABLE2, 2)
    assert int(grown.mesh.tet_mask.sum()) == int(
        softjax.lsystem.grow(softjax.lsystem.TABLE2, 2).mesh.tet_mask.sum()) > 1


def test_evolve_refuses_an_unknown_scheme_or_a_foreign_config():
    with pytest.raises(ValueError, match="unknown scheme 'walker'"):
        softjax.evolve("walker", jax.random.key(0))
    config = softjax.coevo.SCHEMES["gait_material"].Config()
    with pytest.raises(ValueError, match="takes a softjax.coevo.gait_muscle.Config"):
        softjax.evolve("gait_muscle", jax.random.key(0), config)


def test_every_module_says_what_it_exports():
    # each module of the library and the app lists its public names in `__all__`, and each
    # listed name exists (bench scripts included). In a fresh process: some bench scripts
    # switch on float64 when imported, which would leak into the other tests.
    import json
    import pathlib
    import subprocess
    import sys

    root = pathlib.Path(__file__).resolve().parents[1]
    script = """
import importlib, json, pathlib, sys
root = pathlib.Path(sys.argv[1])
missing, unknown = [], []
for package in ("softjax", "experiments", "bench"):
    for path in sorted((root / package).rglob("*.py")):
        name = ".".join(path.relative_to(root).with_suffix("").parts).removesuffix(".__init__")
        module = importlib.import_module(name)
        if not hasattr(module, "__all__"):
            missing.append(name)
            continue
        unknown += [f"{name}.{n}" for n in module.__all__ if not hasattr(module, n)]
print(json.dumps([missing, unknown]))
"""
    out = subprocess.run([sys.executable, "-c", script, str(root)], cwd=root, text=True,
                         capture_output=True, check=True).stdout
    missing, unknown = json.loads(out.strip().splitlines()[-1])
    assert not missing, f"no __all__ in {missing}"
    assert not unknown, f"__all__ names that do not exist: {unknown}"
