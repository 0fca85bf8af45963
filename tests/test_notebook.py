"""notebooks/quickstart.ipynb runs top to bottom at smoke size (SOFTJAX_SMOKE=1), skips its
install cell inside a checkout, and prints what it promises.

Its wall time (aimed at under three minutes on two idle cores) is measured and reported in
the test's output, not asserted: the CI machine is shared and noisy.
"""

import time
from pathlib import Path

import nbformat
import numpy as np
from nbclient import NotebookClient

from softjax import lsystem

NOTEBOOK = Path(__file__).resolve().parents[1] / "notebooks" / "quickstart.ipynb"
CELL_TIMEOUT_SECONDS = 900  # a hung kernel fails the test rather than the whole CI run


def _text(cell) -> str:
    return "".join(o.get("text", "") for o in cell.get("outputs", []) if o["output_type"] ==
                   "stream")


def test_quickstart_notebook_runs_at_smoke_size(monkeypatch, tmp_path, compile_cache):
    monkeypatch.setenv("SOFTJAX_SMOKE", "1")
    # The session's compilation cache (tests/conftest.py), shared with tests/test_app.py's
    # runs of the app: the notebook's smoke evolution compiles what the app's developmental
    # smoke run compiles.
    monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", str(compile_cache))
    nb = nbformat.read(NOTEBOOK, as_version=4)
    assert "%pip install" in nb.cells[1].source and "find_spec" in nb.cells[1].source
    client = NotebookClient(nb, timeout=CELL_TIMEOUT_SECONDS, kernel_name="python3",
                            resources={"metadata": {"path": str(tmp_path)}})
    started = time.perf_counter()
    client.execute()
    print(f"quickstart.ipynb at smoke size: {time.perf_counter() - started:.0f} s")
    code = [c for c in nb.cells if c.cell_type == "code"]
    errors = [o for c in code for o in c.get("outputs", []) if o["output_type"] == "error"]
    assert not errors
    assert _text(code[0]) == ""  # softjax is importable here: nothing installed
    everything = "\n".join(_text(c) for c in code)
    # The Table 2 grammar is printed as the paper writes it.
    assert lsystem.to_text(lsystem.TABLE2) in everything
    # The evolved grammar it prints is a valid genome.
    evolved = _text(code[-2]).split("its grammar:\n", 1)[1]
    assert lsystem.parse(evolved).shape == (7, 5)
    # Figures were drawn (the mesh, the rollout, the frames, the fitness and best body).
    images = [o for c in code for o in c.get("outputs", [])
              if "image/png" in o.get("data", {})]
    assert len(images) >= 5
    tets = int(everything.split(" tets after ")[0].split()[-1])
    assert 1 < tets <= 32 and np.isfinite(tets)
