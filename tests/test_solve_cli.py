import dataclasses
import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import cheetah_ocp.solve
from cheetah_ocp.solve import main
from cheetah_ocp.solvers import solve
from cheetah_ocp.trajectory import load_solution

FAST = ["--horizon", "0.04", "--no-compile"]
#: A file name longer than the file system takes (255 bytes).
LONG = "a" * 300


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
    # The report's numbers are the trajectory's, computed here from the file's arrays.
    with np.load(out) as data:
        x, u = data["x"], data["u"]
    lim = solution.problem.limits
    np.testing.assert_allclose(report["max_motor_torque_nm"], np.abs(u / 2).max(axis=0), rtol=1e-12)
    assert np.all(np.array(report["max_motor_torque_nm"]) <= np.array(report["motor_torque_limit_nm"]) + 1e-6)
    assert report["joint_limit_margin_rad"] == pytest.approx(
        min((x[:, 2:6] - lim.joint_lower).min(), (lim.joint_upper - x[:, 2:6]).min()), abs=1e-12)
    assert report["final_pitch_deg"] == pytest.approx(np.rad2deg(x[-1, 0]), abs=1e-9)
    assert report["initial_pitch_deg"] == pytest.approx(30.0)
    assert 0 <= report["resimulation_gap_deg"] <= 0.01 and 0 <= report["angular_momentum_drift"] <= 1e-6
    assert report["cost"] == pytest.approx(solution.cost) and report["iterations"] == solution.iterations


def test_human_output_in_degrees(tmp_path, capsys):
    out = tmp_path / "drop.npz"
    assert main(["--pitch", "-20", "--pitch-rate", "10", *FAST, "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "converged" in text and "-20.0 deg" in text and "max motor torque" in text
    assert "self-collision: closest links" in text and "keep 5 mm" in text
    assert text.splitlines()[0].endswith(f", cost {load_solution(out).cost:.2f}")


def test_multistart_reports_every_start(tmp_path, capsys):
    out = tmp_path / "best.npz"
    assert main(["--pitch", "40", *FAST, "--starts", "2", "--json", "--out", str(out)]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["converged"]
    assert [run["start"] for run in report["starts"]] == ["default", "random 1", "random 2"]
    assert report["starts"] == load_solution(out).stats["starts"]
    kept = next(run for run in report["starts"] if run["start"] == report["kept_start"])
    assert kept["converged"] and kept["cost"] == report["cost"]
    assert "guess" not in report and report["seed"] == 0 == load_solution(out).stats["seed"]


def test_the_seed_chooses_the_random_starts(capsys):
    """``--seed``: another seed, other random starts (the default start's optimum is the same)."""
    runs = {}
    for seed in ("0", "1"):
        assert main(["--pitch", "40", *FAST, "--starts", "1", "--seed", seed, "--json"]) == 0
        runs[seed] = json.loads(capsys.readouterr().out)
    assert runs["1"]["seed"] == 1
    assert runs["0"]["starts"][0]["cost"] == runs["1"]["starts"][0]["cost"]  # the default start
    assert runs["0"]["starts"][1]["iterations"] != runs["1"]["starts"][1]["iterations"] or \
        runs["0"]["starts"][1]["cost"] != runs["1"]["starts"][1]["cost"]


def test_human_output_lists_the_starts_and_marks_the_kept_one(capsys):
    assert main(["--pitch", "40", *FAST, "--starts", "1"]) == 0
    text = capsys.readouterr().out
    listed = text.split("starts (cost, final pitch; * kept, ! not converged):\n")[1].splitlines()
    assert [line[5:29].strip() for line in listed] == ["default", "random 1"]
    assert [line[2] for line in listed].count("*") == 1


def test_symmetric_starts_are_listed(tmp_path, capsys):
    out = tmp_path / "best.npz"
    assert main(["--pitch", "40", *FAST, "--symmetric", "--json", "--out", str(out)]) == 0
    assert json.loads(capsys.readouterr().out)["converged"]
    stats = load_solution(out).stats
    assert [r["start"] for r in stats["starts"]] == ["default", "reflected", "front + reflected hind",
                                                     "reflected front + hind"]
    assert stats["opposite_drop"]["used"]


def test_the_mirrored_hind_start_is_listed(tmp_path, capsys):
    out = tmp_path / "best.npz"
    assert main(["--pitch", "40", *FAST, "--mirrored-hind", "--json", "--out", str(out)]) == 0
    assert json.loads(capsys.readouterr().out)["converged"]
    stats = load_solution(out).stats
    assert [r["start"] for r in stats["starts"]] == ["default", "mirrored hind"]
    assert stats["opposite_box"]["converged"]


def test_fatrop_on_the_collision_free_box(capsys):
    assert main(["--pitch", "20", "--solver", "fatrop", "--box", "collision_free", *FAST, "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["converged"] and report["min_link_distance_m"] >= 0.005


@pytest.mark.parametrize("solver", ["ipopt", "ip", "ddp"])
def test_not_converged_exits_1(solver, tmp_path, capsys):
    out = tmp_path / "short.npz"
    assert main(["--pitch", "30", *FAST, "--solver", solver, "--max-iter", "1", "--json", "--out", str(out)]) == 1
    report = json.loads(capsys.readouterr().out, parse_constant=_refuse)
    saved = load_solution(out)
    assert not report["converged"] and not saved.converged
    assert saved.stats["options"]["max_iter"] == 1


def _refuse(constant: str) -> None:
    raise AssertionError(f"not strict JSON: {constant}")


def test_negative_numbers_in_any_notation(capsys):
    assert main(["--pitch", "-1e1", "--pitch-rate", "-1.5e1", *FAST, "--json"]) == 0
    report = json.loads(capsys.readouterr().out, parse_constant=_refuse)
    assert report["initial_pitch_deg"] == pytest.approx(-10.0)


def test_a_solver_that_raises_exits_1_with_one_line(monkeypatch, capsys):
    from cheetah_ocp import solve as cli
    from cheetah_ocp.exceptions import SolverFailedError

    def fail(*args, **kwargs):
        raise SolverFailedError("fatrop raised an error, no solution: An exception was raised in the solver.")

    monkeypatch.setattr(cli, "solve", fail)
    assert main(["--pitch", "30", *FAST, "--json"]) == 1
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err.count("\n") == 1 and "no solution" in captured.err


def test_a_diverged_solve_is_not_written_and_exits_1_with_one_line(monkeypatch, tmp_path, capsys):
    """Its states are not finite: no file can hold them, and the run says so in one line."""
    from cheetah_ocp import solve as cli

    real = cli.solve

    def diverged(*args, **kwargs):
        solution = real(*args, **kwargs)
        return dataclasses.replace(solution, xs=np.full_like(solution.xs, np.nan), converged=False,
                                   status="Diverging_Iterates")

    monkeypatch.setattr(cli, "solve", diverged)
    out, plot = tmp_path / "drop.npz", tmp_path / "drop.png"
    assert main(["--pitch", "30", *FAST, "--json", "--out", str(out)]) == 1
    captured = capsys.readouterr()
    assert captured.err == (f"error: {out}: not written: 'x' holds non-finite values "
                            "(the solve did not converge: Diverging_Iterates)\n")
    report = json.loads(captured.out, parse_constant=_refuse)  # the report is printed all the same
    assert report["status"] == "Diverging_Iterates" and report["converged"] is False
    assert main(["--pitch", "30", *FAST, "--json", "--plot", str(plot)]) == 1
    captured = capsys.readouterr()
    assert captured.err == (f"error: {plot}: not written: the trajectory holds non-finite values "
                            "(the solve did not converge: Diverging_Iterates)\n")
    assert json.loads(captured.out, parse_constant=_refuse)["converged"] is False
    assert list(tmp_path.iterdir()) == []


class _FullDisk:
    """A standard output on a full disk: every write fails (ENOSPC)."""

    def write(self, text):
        raise OSError(28, "No space left on device")

    def flush(self):
        pass


def test_a_report_that_cannot_be_printed_exits_1_with_one_line(monkeypatch, capsys):
    """A converged solve whose report cannot reach standard output says so on stderr, in one line."""
    monkeypatch.setattr("sys.stdout", _FullDisk())
    assert main(["--pitch", "30", *FAST, "--json"]) == 1
    assert capsys.readouterr().err == "error: cannot write to standard output (No space left on device)\n"


#: Runs the CLI with a writer of the trajectory file that says when it has written part of the
#: file, then waits for the signal.
_SLOW_WRITE = """
import sys, time, numpy
savez = numpy.savez
def slow(handle, **arrays):
    savez(handle, **arrays)
    handle.flush()
    print("writing", flush=True)
    time.sleep(120)
numpy.savez = slow
import cheetah_ocp.solve
from cheetah_ocp.solve import main
from cheetah_ocp.solvers import solve
raise SystemExit(main(sys.argv[1:]))
"""


def _as_in_a_terminal() -> None:
    """SIGINT and SIGHUP as in a terminal: a job started in the background by a script (as CI may
    run the tests) inherits SIGINT ignored, and an ignored signal stays ignored (as nohup's SIGHUP)."""
    for signum in (signal.SIGINT, signal.SIGHUP):
        signal.signal(signum, signal.SIG_DFL)


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP, signal.SIGINT])
def test_a_signal_while_writing_leaves_no_temporary_file(signum, tmp_path):
    """SIGTERM, SIGHUP or SIGINT (Ctrl-C) during the write ends the CLI with 128 + the signal's number,
    no traceback, and neither the file nor its temporary file is left."""
    out = tmp_path / "drop.npz"
    with subprocess.Popen([sys.executable, "-c", _SLOW_WRITE, "--pitch", "30", *FAST, "--quiet", "--out", str(out)],
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                          preexec_fn=_as_in_a_terminal) as process:
        try:
            assert process.stdout.readline() == "writing\n"
            assert [p.name.startswith(".cheetah_ocp-") for p in tmp_path.iterdir()] == [True]
            process.send_signal(signum)
            assert process.wait(timeout=60) == 128 + signum
        finally:
            process.kill()
        assert "Traceback" not in process.stderr.read()
    assert list(tmp_path.iterdir()) == []


#: Runs the CLI, saying when its solve begins.
_SAYS_SOLVING = """
import sys
import cheetah_ocp.solve
solve = cheetah_ocp.solve.solve
def solving(*args, **kwargs):
    print("solving", flush=True)
    return solve(*args, **kwargs)
cheetah_ocp.solve.solve = solving
raise SystemExit(cheetah_ocp.solve.main(sys.argv[1:]))
"""


def test_ctrl_c_ends_an_ipopt_solve_at_once(tmp_path):
    """SIGINT during an Ipopt solve (full size, 7-10 s) ends the CLI at once, by the signal, with no
    traceback and no file (CasADi would catch Python's KeyboardInterrupt, and Ipopt go on)."""
    out = tmp_path / "drop.npz"
    with subprocess.Popen([sys.executable, "-c", _SAYS_SOLVING, "--pitch", "90", "--quiet", "--out", str(out)],
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                          preexec_fn=_as_in_a_terminal) as process:
        try:
            assert process.stdout.readline() == "solving\n"
            time.sleep(1.0)  # into Ipopt's iterations
            sent = time.perf_counter()
            process.send_signal(signal.SIGINT)
            assert process.wait(timeout=60) == -signal.SIGINT
            assert time.perf_counter() - sent < 2.0
        finally:
            process.kill()
        assert "Traceback" not in process.stderr.read()
    assert list(tmp_path.iterdir()) == []


def test_an_ignored_hangup_stays_ignored_while_writing(tmp_path):
    """Under nohup (SIGHUP ignored) a hangup during the write does not end the CLI: the file is written."""
    out, script = tmp_path / "drop.npz", _SLOW_WRITE.replace("time.sleep(120)", "time.sleep(3)")
    with subprocess.Popen([sys.executable, "-c", script, "--pitch", "30", *FAST, "--quiet", "--out", str(out)],
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                          preexec_fn=lambda: signal.signal(signal.SIGHUP, signal.SIG_IGN)) as process:
        try:
            assert process.stdout.readline() == "writing\n"
            process.send_signal(signal.SIGHUP)
            assert process.wait(timeout=60) == 0
        finally:
            process.kill()
    assert [p.name for p in tmp_path.iterdir()] == ["drop.npz"]


def test_help_states_units_defaults_and_exit_codes(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--help"])
    assert exit_.value.code == 0
    text = capsys.readouterr().out
    assert "[deg]" in text and "default: 0.001" in text and "exit codes: 0 converged" in text


@pytest.mark.parametrize(("argv", "message"), [
    (["--pitch", "nan"], "must be finite"),
    (["--pitch", "inf"], "must be finite"),
    (["--pitch", "181"], "outside [-180, 180]"),
    (["--pitch", "10", "--horizon", "0"], "horizon must be a positive"),
    (["--pitch", "10", "--horizon", "1e300", "--dt", "1e300"], "horizon must be a positive number of seconds up to 10"),
    (["--pitch", "10", "--horizon", "0.5", "--dt", "0.003"], "does not divide the horizon"),
    (["--pitch", "10", "--solver", "snopt"], "unknown --solver 'snopt'"),
    (["--pitch", "10", "--model", "toy"], "unknown --model 'toy'"),
    (["--pitch", "10", "--box", "huge"], "unknown --box 'huge'"),
    (["--pitch", "10", "--starts", "-1"], "--starts -1: must be from 0 to 100"),
    (["--pitch", "10", "--starts", "2", "--solver", "ddp"], "0 with --solver ddp"),
    (["--pitch", "10", "--symmetric", "--solver", "ddp"], "--symmetric: not with --solver ddp"),
    (["--pitch", "10", "--symmetric", "--box", "paper"], "symmetric starts need a joint box"),
    (["--pitch", "10", "--mirrored-hind", "--solver", "ddp"], "--mirrored-hind: not with --solver ddp"),
    (["--pitch", "10", "--mirrored-hind", "--box", "collision_free"], "mirrored-hind starts need a joint box"),
    (["--pitch", "10", "--mirrored-hind", "--box", "paper"], "mirrored-hind starts need a joint box"),
    (["--pitch", "10", "--out", "/nonexistent/dir/x.npz"], "cannot write there"),
    (["--pitch", "10", "--plot", "/proc/x.png"], "cannot write there"),
    (["--pitch", "10", "--out", "/tmp"], "must end in .npz"),
    (["--pitch", "10", "--out", "drop.txt"], "must end in .npz"),
    (["--pitch", "10", "--plot", "drop.pdf"], "must end in .png"),
    (["--pitch", "10", "--out", ".npz"], "must end in .npz, after a name (NAME.npz)"),
    (["--pitch", "10", "--out", "no\ndir/x.npz"], r"--out no\ndir/x.npz: cannot write there"),
    (["--pitch", "10", "--guess", "no\nfile.npz"], r"no\nfile.npz"),
    (["--pitch", "10", "--starts", "101"], "--starts 101: must be from 0 to 100"),
    (["--pitch", "10", "--starts", "1", "--seed", "-1"], "--seed -1: must be an integer >= 0, with --starts"),
    (["--pitch", "10", "--seed", "3"], "--seed 3: must be an integer >= 0, with --starts"),
    (["--pitch", "-inf"], "must be finite"),
    (["--pitch", "-1e400"], "must be finite"),
    (["--pitch", "-180.0001"], "--pitch -180.0001 deg is outside"),
    (["--pitch", "10", "--pitch-rate", "-4000"], "--pitch-rate -4000.0 deg/s is outside [-3600, 3600]"),
    (["--pitch", "10", "--dt", "1e-300"], "from 1 to 50000 are supported"),
    (["--pitch", "10", "--max-iter", "-1"], "--max-iter -1: must be from 0 to 100000"),
    (["--pitch", "10", "--max-iter", "100001"], "--max-iter 100001: must be from 0 to 100000"),
    (["--pitch", "10", "--max-iter", "4294967296"], "--max-iter 4294967296: must be from 0 to 100000"),
    (["--pitch", "10", "--pitch-r", "-1e2"], "unrecognized arguments: --pitch-r"),
    (["--pitch", "10", "--pitch-r", "5"], "unrecognized arguments: --pitch-r"),
    (["--pitch", "10", "--out", f"{LONG}.npz"], "cannot write there (File name too long)"),
    (["--pitch", "10", "--plot", f"{LONG}.png"], "cannot write there (File name too long)"),
    (["--pitch", "10", "--guess", f"{LONG}.npz"], "cannot read (File name too long)"),
    (["--pitch", "10", "--guess", "/nonexistent/drop.npz"], "error: --guess /nonexistent/drop.npz: "),
    (["--pitch", "10", "--guess", "/tmp"], "error: --guess /tmp: "),
    ([], "the following arguments are required: --pitch"),
])
def test_bad_input_exits_2_with_one_line(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err
    assert err.count("\n") == 1 and "Traceback" not in err


def test_guess_from_a_trajectory_file(tmp_path, capsys):
    """``--guess``: the solution of the drop 5 deg closer to level starts this one, in fewer iterations
    than from scratch; a file of another horizon, or with a multi-start, is refused."""
    neighbour = tmp_path / "25.npz"
    assert main(["--pitch", "25", *FAST, "--out", str(neighbour), "--quiet"]) == 0
    assert main(["--pitch", "30", *FAST, "--json"]) == 0
    cold = json.loads(capsys.readouterr().out)
    assert main(["--pitch", "30", *FAST, "--json", "--guess", str(neighbour)]) == 0
    warm = json.loads(capsys.readouterr().out)
    assert warm["converged"] and warm["iterations"] < cold["iterations"]
    assert warm["guess"]["file"] == str(neighbour) and "guess" not in cold
    assert warm["cost"] == pytest.approx(cold["cost"], rel=1e-6)
    assert main(["--pitch", "30", "--horizon", "0.05", "--no-compile", "--guess", str(neighbour)]) == 2
    err = capsys.readouterr().err
    assert "its horizon and dt are 0.04 s and 0.001 s, the problem's 0.05 s" in err and err.count("\n") == 1
    assert main(["--pitch", "30", *FAST, "--starts", "1", "--guess", str(neighbour)]) == 2
    assert "--guess: not with --starts, --symmetric or --mirrored-hind" in capsys.readouterr().err
    assert main(["--pitch", "30", *FAST, "--mirrored-hind", "--guess", str(neighbour)]) == 2
    assert "--guess: not with --starts, --symmetric or --mirrored-hind" in capsys.readouterr().err


def test_guess_file_multipliers_start_the_same_solver(tmp_path, capsys, monkeypatch):
    """``--guess``: a file's multipliers start a solve of the solver that found it on the same problem
    (but for the drop); another solver, or another problem, takes its states and torques alone."""
    neighbour, alone = tmp_path / "25.npz", tmp_path / "25_alone.npz"
    passed = []

    def spy(problem, options, guess=None, duals=None, compiled=True):
        passed.append(duals)
        return solve(problem, options, guess=guess, duals=duals, compiled=compiled)

    assert main(["--pitch", "25", *FAST, "--solver", "ip", "--out", str(neighbour), "--quiet"]) == 0
    with np.load(neighbour) as data:
        assert {"duals_0", "duals_1", "duals_2"} <= set(data.files)
        np.savez(alone, **{key: data[key] for key in data.files if not key.startswith("duals_")})
        saved = tuple(data[f"duals_{i}"] for i in range(3))
    monkeypatch.setattr(cheetah_ocp.solve, "solve", spy)
    runs = {}
    for name, source, solver, box in (("ip", neighbour, "ip", "mechanical"), ("ip alone", alone, "ip", "mechanical"),
                                      ("ipopt", neighbour, "ipopt", "mechanical"),
                                      ("ip other box", neighbour, "ip", "paper")):
        out = tmp_path / f"{name}.npz"
        assert main(["--pitch", "30", *FAST, "--solver", solver, "--box", box, "--guess", str(source),
                     "--out", str(out)]) == 0
        runs[name] = load_solution(out)
        shown = capsys.readouterr().out
        assert f"started from {source} (states, torques and multipliers)" in shown if name == "ip" else \
            f"started from {source} (states and torques; no multipliers of this solver and problem)" in shown
    assert [runs[name].stats["guess"]["multipliers"] for name in runs] == [True, False, False, False]
    assert passed[1:] == [None, None, None]  # in the order of runs: ip, ip alone, ipopt, ip other box
    assert len(passed[0]) == 3 and all(np.array_equal(a, b) for a, b in zip(passed[0], saved, strict=True))
    assert runs["ip"].stats["guess"]["file"] == str(neighbour)
    assert runs["ip"].cost == pytest.approx(runs["ip alone"].cost, rel=1e-6)
    assert runs["ip"].iterations <= runs["ip alone"].iterations  # measured 5 and 5 on this 40-interval drop


def test_a_guess_file_of_absurd_values_is_refused_naming_the_file(tmp_path, capsys):
    """A trajectory file whose states are finite but 1e20: no solve, one line naming the file, exit 2."""
    neighbour, absurd = tmp_path / "25.npz", tmp_path / "absurd.npz"
    assert main(["--pitch", "25", *FAST, "--out", str(neighbour), "--quiet"]) == 0
    with np.load(neighbour) as data:
        arrays = {key: data[key] for key in data.files}
    np.savez(absurd, **{**arrays, "x": arrays["x"] + 1e20, "q": arrays["q"] + 1e20})
    assert main(["--pitch", "30", *FAST, "--guess", str(absurd), "--json"]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err == (f"error: --guess {absurd}: the guess holds 1e+20 in magnitude, above 10000 "
                            "(rad, rad/s, N m): not a motion of this robot\n")
