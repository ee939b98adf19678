"""The bench commands: accuracy and speed as JSON, the speed-against-error report (its Pareto front,
CSV, Markdown table and plots, from a synthetic set of runs and one real tiny run through the
command line), and the message build time."""
import csv
import json
import os

import pytest

from sph_ros.bench import cli
from sph_ros.bench.speed import DEEP_TANK_FLUID
from sph_ros.bench.cases import SOLVERS
from sph_ros.bench.report import (COLUMNS, markdown_table, pareto_front, plan,
                                  sweep_rows_to_results, write_report)
from sph_ros.bench.sweep import StudyError, load_study, sweep


def test_pareto_front():
    """pareto_front keeps the points no other point beats in both cost and error."""
    points = [(1.0, 0.5), (2.0, 0.2), (3.0, 0.3), (4.0, 0.1), (0.5, 0.9), (2.0, 0.25)]
    assert sorted(pareto_front(points)) == [0, 1, 3, 4]


def _fake(case, solver, particles, cost, error, metrics):
    return {"case": case, "solver": solver, "kernel": "cubic_spline", "boundary": "particles",
            "particles": particles, "spacing": 0.01, "resolution": 10, "dt_mode": "adaptive cfl 0.2",
            "wall_s": cost, "sim_s": 1.0, "rtf": 1.0 / cost, "wall_per_sim_s": cost, "compile_s": 1.0,
            "steps": 100, "error": error, "error_metric": "front_error_shifted",
            "density_error_avg": 0.01, "density_error_max": 0.1, "compression_avg": 0.001,
            "compression_max": 0.01, "metrics": metrics, "overrides": {"cfl_factor": 0.1}}


def test_a_run_that_blows_up_is_listed_and_the_report_goes_on(tmp_path):
    """A run that blows up is logged, listed with its reason apart from the table, and the next
    run goes on."""
    # the seed's model with C = 500 and no viscosity blows up in its first step on the 10-layer tank
    study = {"runs": [{"case": "hydrostatic", "solver": "muller2003", "resolution": 10,
                       "overrides": {"viscosity": 0.0, "gas_constant": 500.0}},
                      {"case": "dam_break", "solver": "dfsph", "resolution": 10, "overrides": {}}]}
    study = load_study(study)
    lines = []
    done = sweep(study, out=tmp_path / "runs", scheduler="none",
                 log=lambda line, **_: lines.append(line))
    results, unstable = sweep_rows_to_results(done["rows"], study["runs"])
    assert [(r["case"], r["solver"]) for r in results] == [("dam_break", "dfsph")]
    assert [u[:3] for u in unstable] == [("hydrostatic", "muller2003", 10)]
    assert "speed_of_sound" in unstable[0][4] and "FAILED" in lines[1]
    write_report(results, tmp_path, unstable=unstable)
    table = (tmp_path / "table.md").read_text()
    assert "Runs that failed" in table and "hydrostatic muller2003 res 10" in table
    assert table.count("| hydrostatic |") == 0 and table.count("| dam_break |") == 1


def test_report_files(tmp_path):
    """write_report writes the CSV, the Markdown table with its machine line and one plot per
    case."""
    dam = {"front_error": 0.1, "front_error_shifted": 0.05, "front_shift": -0.1, "height_error": 0.03,
           "front_Z_at_T3": 4.9}
    results = [_fake("dam_break", "wcsph", 1000, 10.0, 0.05, dam),
               _fake("dam_break", "dfsph", 1000, 5.0, 0.02, dam),
               _fake("dam_break", "dfsph", 4000, 20.0, 0.01, dam)]
    plots = write_report(results, tmp_path, elapsed_s=60.0)
    assert plots == ["dam_break"]
    assert (tmp_path / "dam_break.png").stat().st_size > 1000
    with open(tmp_path / "runs.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert list(rows[0]) == list(COLUMNS) and len(rows) == 3
    assert json.loads(rows[1]["metrics"])["front_shift"] == -0.1
    table = (tmp_path / "table.md").read_text()
    assert "took 1.0 minutes" in table and table.count("| dam_break |") == 3
    assert f"{os.cpu_count()} cores" in table.split("| ")[0]  # the machine, before the table
    assert "unshifted 0.100" in markdown_table(results)


def test_quick_plan_is_small_and_covers_every_case_and_solver():
    """The quick plan is small and covers every case and solver; the full plan holds the
    variants."""
    runs = plan(quick=True)
    assert "pbf" in SOLVERS
    assert {(case, solver) for case, solver, _, _ in runs} == {
        (c, s) for c in ("hydrostatic", "dam_break", "sloshing", "cube_to_sphere", "laplace_droplet")
        for s in SOLVERS}
    assert len(runs) <= 7 * len(SOLVERS)
    full = plan()
    assert any(o.get("cfl_factor") for _, _, _, o in full)
    assert any(o.get("kernel") == "wendland_c2" for _, _, _, o in full)
    # the 30-layer sloshing variant with the wide kernel (21600 particles) runs for dfsph only
    assert [(c, s, r) for c, s, r, o in full if o.get("effective_radius")] == [("sloshing", "dfsph", 30)]
    # the seed's wall rule instead of wall particles: wcsph only (dfsph's scenes refuse it)
    assert [(c, s) for c, s, _, o in full if o.get("boundary") == "collision"] == [("hydrostatic", "wcsph")]
    # pbf's artificial viscosity is fixed at 0 (its viscosity is XSPH): no such variant for it,
    # but the time-step and kernel variants it takes
    pbf = [o for _, s, _, o in full if s == "pbf" and o]
    assert pbf and not any("artificial_viscosity" in o for o in pbf)
    assert {o.get("kernel") for o in pbf} >= {"wendland_c2", "muller2003"}
    assert any(o.get("artificial_viscosity") for _, s, _, o in full if s == "dfsph")


def test_a_run_a_solver_cannot_take_is_refused_before_the_report_runs():
    """A study run setting a key its solver fixes (pbf's artificial viscosity, the seed's kernel)
    is refused naming the run and the key; the fixed value itself and keys fixed for other solvers
    are taken."""
    def study(solver, overrides):
        return {"runs": [{"case": "dam_break", "solver": solver, "resolution": 10,
                          "overrides": overrides}]}
    for solver, overrides, key in [("pbf", {"artificial_viscosity": 0.03}, "artificial_viscosity"),
                                   ("muller2003", {"kernel": "wendland_c2"}, "kernel"),
                                   ("pbf", {"viscosity": 0.001}, "viscosity")]:
        with pytest.raises(StudyError) as caught:
            load_study(study(solver, overrides))
        assert caught.value.key == f"runs[0].overrides.{key}" and solver in str(caught.value)
    load_study(study("pbf", {"artificial_viscosity": 0.0, "cfl_factor": 0.4}))
    load_study(study("dfsph", {"artificial_viscosity": 0.03}))
    load_study(study("wcsph", {"viscosity": 0.001}))


def test_accuracy_json(capsys):
    """`bench accuracy --json` prints each run's case, solver, particles, error and times."""
    assert cli.main(["accuracy", "--json", "--case", "dam_break", "--solver", "dfsph",
                     "--resolution", "8"]) == 0
    out = json.loads(capsys.readouterr().out)
    (case,) = out["cases"]
    assert {"case", "solver", "particles", "error", "error_metric", "wall_s", "sim_s"} <= set(case)
    assert case["case"] == "dam_break" and case["solver"] == "dfsph" and case["particles"] == 8 * 4 * 8
    assert case["error_metric"] == "front_error_shifted"
    assert 0.0 <= case["error"] < 0.3 and case["sim_s"] == pytest.approx(3.3 / (9.81 / 0.05715) ** 0.5, rel=0.02)


def test_every_solver_of_the_cases_is_a_choice_of_accuracy_report_and_stability(capsys):
    """`bench accuracy`, `report` and `stability` take every solver of the validation cases (pbf
    included) from one list, so a new solver is not left out of a command."""
    from sph_ros.bench import stability

    assert set(SOLVERS) <= set(stability.SOLVERS)
    assert cli.main(["accuracy", "--json", "--case", "dam_break", "--solver", "pbf",
                     "--resolution", "8"]) == 0
    (case,) = json.loads(capsys.readouterr().out)["cases"]
    assert case["solver"] == "pbf" and case["particles"] == 8 * 4 * 8
    for command in ("accuracy", "report"):
        with pytest.raises(SystemExit):
            cli.main([command, "--solver", "sph2000"])
        assert "'pbf'" in capsys.readouterr().err  # the choices the refusal lists


def test_speed_json_and_profile(capsys):
    """`bench speed --json --profile` prints the figures of each case, its machine and a per-pass
    breakdown that sums to no more than the step."""
    assert cli.main(["speed", "--json", "--profile", "--scene", "dam_break", "--seconds", "0.3"]) == 0
    output = json.loads(capsys.readouterr().out)
    (case,) = output["cases"]
    host = output["machine"]  # the machine the figures come from
    assert host["cores"] == os.cpu_count() and host["numba_threads"] >= 1 and host["llvm_cpu"]
    assert host["vector"] in ("avx512f", "avx2", "avx", "sse4.2", "")
    assert {"case", "particles", "solver", "particle_steps_per_s", "compile_s", "scene", "rtf",
            "density_error_avg", "peak_memory_mb"} <= set(case)
    assert case["scene"] == "dam_break" and case["particles"] == 1024 and case["rtf"] > 0
    assert 0 <= case["density_error_avg"] < 0.2 and case["peak_memory_mb"] > 10
    profile = case["profile_ms"]
    for name in ("neighbour search", "density", "forces", "integration", "boundary", "message build",
                 "python", "step"):
        assert profile[name] >= 0, name
    passes = sum(v for k, v in profile.items() if k not in ("step", "message build", "python"))
    assert profile["neighbour search"] > 0 and passes <= profile["step"] * 1.0001
    assert cli.main(["speed", "--json", "--scene", "splash_dam_break", "--seconds", "0.2"]) == 0
    (splash,) = json.loads(capsys.readouterr().out)["cases"]
    assert splash["solver"] == "dfsph" and splash["particles"] == 6859
    # SPlisHSPlasH's minimums: 2 density iterations, 1 divergence iteration
    assert splash["density_iterations"] >= 2 and splash["divergence_iterations"] >= 1


def test_speed_reports_a_case_that_blows_up_and_runs_the_others(capsys, monkeypatch):
    """A speed case that becomes unstable is reported with its error, and the next case still
    runs."""
    # the 15 cm tank at 10 ms steps under the force condition at its largest and a 0.5% tolerance
    # blows up within a few steps (test_simulation.py, test_a_blown_up_run_stops_with_the_reason)
    monkeypatch.setattr(cli, "SPEED_CASES", [
        ("boom", "tank", {"time_step_max": 0.01, "force_factor": 1.0,
                          "dfsph.density_tolerance": 0.005, "fluid": DEEP_TANK_FLUID}),
        ("calm", "dam_break", {})])
    assert cli.main(["speed", "--json", "--seconds", "0.2"]) == 0
    boom, calm = json.loads(capsys.readouterr().out)["cases"]
    assert boom["case"] == "boom" and "became unstable" in boom["error"] and "rtf" not in boom
    assert calm["case"] == "calm" and calm["rtf"] > 0


def test_message_prints_the_build_time_of_each_count(capsys):
    """`bench message --count N` prints one positive build time per count, in both frames."""
    assert cli.main(["message", "--count", "1000", "--count", "2000"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split(",")[1].split()[0] for line in lines] == ["1000", "2000"]
    for line in lines:
        plain, rotated = (float(part.split(" ms")[0]) for part in line.split(": ")[1:])
        assert plain > 0.0 and rotated > 0.0


def test_stability_json_on_a_tiny_matrix(capsys):
    """`bench stability --json` on one scene, solver and two cases (one skipped) prints a cell per
    case with the outcome and figures, and the machine."""
    assert cli.main(["stability", "--json", "--scenes", "tank", "--solvers", "dfsph", "--cases",
                     "flip_1g", "long_tilt", "--spacing", "0.03", "--long-steps", "50"]) == 0
    output = json.loads(capsys.readouterr().out)
    flip, long_tilt = output["cases"]
    fields = {"scene", "solver", "case", "outcome", "rollbacks", "leaked", "spilled", "max_speed",
              "max_density_error", "wall_s"}
    assert fields <= set(flip) and fields <= set(long_tilt)
    assert (flip["scene"], flip["solver"], flip["case"]) == ("tank", "dfsph", "flip_1g")
    assert flip["outcome"] in ("ok", "rolled back") and flip["leaked"] == 0
    # the open tank flipped: liquid leaves through its opening and is counted as spilled
    assert flip["spilled"] > 0 and 0.0 < flip["max_speed"] < 20.0 and flip["wall_s"] > 0.0
    assert long_tilt["figures"]["steps"] == 50 and long_tilt["outcome"] in ("ok", "rolled back")
    assert output["machine"]["cores"] == os.cpu_count() and output["spacing"] == {"tank": 0.03}


def test_stability_lists_cases_that_do_not_apply_and_refuses_unknown_names(capsys):
    """A case that does not apply to a scene is printed as skipped with the reason; an unknown case
    name is refused with the allowed ones."""
    assert cli.main(["stability", "--scenes", "l_tank", "--solvers", "dfsph", "--cases", "slosh"]) == 0
    out = capsys.readouterr().out
    assert "| l_tank | dfsph | slosh | skipped |" in out and "no analytic sloshing mode" in out
    assert cli.main(["stability", "--cases", "flip_2g"]) == 2
    assert "unknown case 'flip_2g'" in capsys.readouterr().err
