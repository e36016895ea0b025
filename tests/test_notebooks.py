"""The notebooks run: every code cell of each, in order, in one namespace (no Jupyter kernel needed)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))


def run_notebook(path: Path) -> dict:
    """Execute a notebook's code cells in order; the namespace they leave."""
    namespace: dict = {"__name__": "__main__"}
    for index, cell in enumerate(json.loads(path.read_text())["cells"]):
        if cell["cell_type"] == "code":
            exec(compile("".join(cell["source"]), f"{path.name}, cell {index}", "exec"), namespace)
    return namespace


def test_there_are_notebooks():
    assert [path.name for path in NOTEBOOKS] == ["design_a_landing.ipynb"]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda path: path.stem)
def test_notebook_runs_and_says_what_it_shows(path, tmp_path, monkeypatch):
    """The landing notebook's claims hold where it runs: the solves converge, the kept start
    is the lowest optimum, the warm start needs fewer iterations than the cold one and
    reaches its cost, and the file round-trips."""
    monkeypatch.chdir(tmp_path)
    ns = run_notebook(path)
    solution, best, warm, loaded = ns["solution"], ns["best"], ns["warm"], ns["loaded"]
    assert solution.converged and best.converged and warm.converged
    assert best.cost <= solution.cost + 1e-6
    assert best.cost == min(run["cost"] for run in best.stats["starts"] if run["converged"])
    assert warm.iterations < solution.iterations and warm.cost == pytest.approx(solution.cost, abs=1.0)
    assert loaded.converged and np.array_equal(loaded.xs, best.xs) and np.array_equal(loaded.us, best.us)
    assert solution.angular_momentum_drift <= 1e-6 and solution.resimulation_gap_deg <= 0.01
