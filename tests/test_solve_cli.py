import json

import numpy as np
import pytest

from cheetah_ocp.solve import main
from cheetah_ocp.trajectory import load_solution

FAST = ["--horizon", "0.04", "--no-compile"]


def test_json_report_and_files(tmp_path, capsys):
    out, plot = tmp_path / "drop.npz", tmp_path / "drop.png"
    code = main(["--pitch", "30", *FAST, "--json", "--out", str(out), "--plot", str(plot)])
    assert code == 0
    report = json.loads(capsys.readouterr().out)
    for key in ("status", "converged", "iterations", "solve_time_s", "cost", "final_pitch_deg",
                "max_motor_torque_nm", "motor_torque_limit_nm", "joint_limit_margin_rad",
                "angular_momentum_drift", "resimulation_gap_deg"):
        assert key in report
    assert report["converged"] is True
    assert len(report["max_motor_torque_nm"]) == 4
    assert report["motor_torque_limit_nm"] == [18.0, 26.0, 18.0, 26.0]
    assert report["final_pitch_deg"] < 30.0
    solution = load_solution(out)
    assert np.rad2deg(solution.xs[0, 0]) == pytest.approx(30.0)
    assert plot.stat().st_size > 10_000


def test_human_output_in_degrees(capsys):
    assert main(["--pitch", "-20", "--pitch-rate", "10", *FAST]) == 0
    text = capsys.readouterr().out
    assert "converged" in text and "-20.0 deg" in text and "max motor torque" in text
    assert "self-collision: closest links" in text and "keep 5 mm" in text


def test_multistart_reports_every_start(tmp_path, capsys):
    out = tmp_path / "best.npz"
    assert main(["--pitch", "40", *FAST, "--starts", "2", "--json", "--out", str(out)]) == 0
    assert json.loads(capsys.readouterr().out)["converged"]
    assert len(load_solution(out).stats["starts"]) == 3


def test_fatrop_on_the_collision_free_box(capsys):
    assert main(["--pitch", "20", "--solver", "fatrop", "--box", "collision_free", *FAST, "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["converged"] and report["min_link_distance_m"] >= 0.005


def test_not_converged_exits_1(tmp_path, capsys, monkeypatch):
    from cheetah_ocp import shooting

    original = shooting.ShootingOptions
    monkeypatch.setattr(shooting, "ShootingOptions", lambda **kw: original(**kw, max_iter=1))
    out = tmp_path / "short.npz"
    assert main(["--pitch", "30", *FAST, "--quiet", "--out", str(out)]) == 1
    assert not load_solution(out).converged


@pytest.mark.parametrize(("argv", "message"), [
    (["--pitch", "nan"], "must be finite"),
    (["--pitch", "inf"], "must be finite"),
    (["--pitch", "181"], "outside [-180, 180]"),
    (["--pitch", "10", "--horizon", "0"], "horizon must be a positive"),
    (["--pitch", "10", "--horizon", "0.5", "--dt", "0.003"], "does not divide the horizon"),
    (["--pitch", "10", "--solver", "snopt"], "unknown --solver 'snopt'"),
    (["--pitch", "10", "--model", "toy"], "unknown --model 'toy'"),
    (["--pitch", "10", "--box", "huge"], "unknown --box 'huge'"),
    (["--pitch", "10", "--starts", "-1"], "--starts -1: must be >= 0"),
    (["--pitch", "10", "--starts", "2", "--solver", "ddp"], "0 with --solver ddp"),
    (["--pitch", "10", "--out", "/nonexistent/dir/x.npz"], "cannot write there"),
    ([], "the following arguments are required: --pitch"),
])
def test_bad_input_exits_2_with_one_line(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err
    assert err.count("\n") == 1 and "Traceback" not in err
