"""The notebooks run: every code cell of each, in order, in one namespace (no Jupyter kernel needed)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))


def run_notebook(path: Path) -> dict:
    """Execute a notebook's code cells in order, IPython's ``%`` magics left out; the namespace they leave."""
    namespace: dict = {"__name__": "__main__"}
    for index, cell in enumerate(json.loads(path.read_text())["cells"]):
        if cell["cell_type"] == "code":
            source = "".join(line for line in cell["source"] if not line.lstrip().startswith("%"))
            exec(compile(source, f"{path.name}, cell {index}", "exec"), namespace)
    return namespace


def test_the_notebooks_are_found():
    assert "design_a_landing.ipynb" in [path.name for path in NOTEBOOKS]


def test_the_landing_notebook_runs_and_its_claims_hold(tmp_path, monkeypatch):
    """``design_a_landing.ipynb``, run whole (full-size drops, N = 500: what it shows; about
    15 s on a warm compile cache): every solve converges; the kept start is the lowest
    optimum and lands closer to level than the default one; the collision-free box lands
    farthest from level; the unbounded optimum exceeds the URDF's joint speeds and the bounded one
    keeps them, farther from level at a higher cost; the warm start needs fewer iterations than
    the cold one, to about its cost; the file round-trips; the figure has its six panels."""
    path = next(p for p in NOTEBOOKS if p.name == "design_a_landing.ipynb")
    monkeypatch.chdir(tmp_path)
    ns = run_notebook(path)
    solution, best, warm, loaded, boxes = ns["solution"], ns["best"], ns["warm"], ns["loaded"], ns["boxes"]
    bounded = ns["bounded"]
    assert all(run.converged for run in (solution, best, warm, ns["neighbour"], bounded, *boxes.values()))
    assert best.cost <= solution.cost + 1e-6
    assert best.cost == min(run["cost"] for run in best.stats["starts"] if run["converged"])
    assert abs(best.final_pitch) < abs(solution.final_pitch)
    assert max(boxes, key=lambda box: abs(boxes[box].final_pitch)) == "collision_free"
    assert np.any(solution.max_joint_speeds() > solution.joint_speed_limits())
    assert np.all(bounded.max_joint_speeds() <= bounded.joint_speed_limits() + 1e-6)
    assert abs(bounded.final_pitch) > abs(solution.final_pitch) and bounded.cost > solution.cost
    assert warm.iterations < solution.iterations and warm.cost == pytest.approx(solution.cost, abs=1.0)
    assert loaded.converged and np.array_equal(loaded.xs, best.xs) and np.array_equal(loaded.us, best.us)
    assert solution.angular_momentum_drift <= 1e-6 and solution.resimulation_gap_deg <= 0.01
    figure = ns["solution_figure"](solution)
    assert sum(ax.axison for ax in figure.axes) == 6
