"""`bench sweep` (bench/sweep.py): study files and their errors, the same figures serially, on a
LocalCluster of two workers and on a scheduler started apart (`dask scheduler`, two `dask worker`),
a run that blows up recorded while the others finish, and resume skipping the finished runs."""
import csv
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from sph_ros.bench import cli
from sph_ros.bench.sweep import StudyError, load_study, read_results, run_id, sweep

# A tiny hydrostatic tank (216 particles, 0.3 s): each run well under a second once compiled.
TINY = {"name": "tiny", "case": "hydrostatic", "solver": "dfsph", "resolution": 6,
        "options": {"duration": 0.3, "ramp": 0.1},
        "vary": {"artificial_viscosity": [0.0, 0.02], "cfl_factor": [0.2, 0.3]}}
# what a run computes (not its timing, host or process): equal wherever it runs
FIGURES = ("particles", "error", "metric.bottom_pressure_error", "metric.pressure_slope_error",
           "metric.profile_l2_error", "metric.surface_height_error", "metric.spurious_speed",
           "density_error_avg", "density_error_max", "compression_avg", "compression_max", "steps",
           "sim_s")


def _write(folder, study, name="study.yaml"):
    path = Path(folder) / name
    path.write_text(yaml.safe_dump(study))
    return path


def _figures(result):
    return {r["run_id"]: {k: r[k] for k in FIGURES} for r in result["rows"]}


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    folder = tmp_path_factory.mktemp("serial")
    return sweep(_write(folder, TINY), out=folder / "out", scheduler="none", log=lambda *a, **k: None)


def test_bad_study_files_name_the_file_and_the_key(tmp_path):
    """Each mistake in a study file is refused before anything runs, naming the file and the key."""
    cases = [({**TINY, "vary": {"resolutoin": [6, 8]}}, "vary.resolutoin", "unknown key"),
             ({**TINY, "colour": "red"}, "colour", "unknown key"),
             ({**TINY, "vary": {"cfl_factor": {"grid": [0.1, 0.4]}}}, "vary.cfl_factor.grid",
              "[start, stop, count]"),
             ({**TINY, "vary": {"cfl_factor": {"random": [0.1, 0.4]}}}, "samples", "random keys"),
             ({**TINY, "case": "no_such_case"}, "case", "not a validation case"),
             ({**TINY, "measure": ["force"]}, "measure", "'force'"),
             ({**TINY, "overrides": {"visocsity": 0.1}}, "overrides.visocsity", "not a scene key"),
             ({"scene": "tank", "vary": {"gravity.tilt": [1]}}, "duration", "simulated seconds"),
             ({"scene": "tank", "duration": 1, "vary": {"gravity.tilt": [1]}}, "vary.gravity.tilt",
              "unknown key"),
             ({"scene": "tank", "duration": 1, "gravity": {"tilt_deg": 5, "axis": "q"}},
              "gravity.axis", "x (roll)"),
             ({"scene": "tank", "duration": 1, "gravity": {"tilt_deg": "ten"}}, "gravity.tilt_deg",
              "a number"),
             ({"scene": "tank", "duration": 1, "gravity": [[0, 0, 0, "g"]]}, "gravity", "numbers"),
             ({"scene": "tank", "duration": 1, "gravity": [[0, 0, 0, -9.81]],
               "vary": {"gravity.tilt_deg": [5]}}, "vary.gravity.tilt_deg", "a table"),
             ({"case": "hydrostatic", "container": {"roll": 5}}, "container", "scene study"),
             ({"scene": "tank", "duration": 1, "container": {"pick_plase": 0.1}},
              "container.pick_plase", "unknown key"),
             ({"scene": "tank", "duration": 1, "container": {"pick_place": -0.1}},
              "container.pick_place", "> 0"),
             ({"scene": "tank", "duration": 1, "container": {"roll": 5}, "gravity": {}},
              "container", "not both")]
    for i, (study, key, words) in enumerate(cases):
        path = _write(tmp_path, study, f"bad{i}.yaml")
        with pytest.raises(StudyError) as caught:
            load_study(path)
        assert caught.value.key == key, (study, str(caught.value))
        assert str(caught.value).startswith(f"{path}: {key}: ") and words in str(caught.value)
    # the command line prints it and exits 2 without running anything
    assert cli.main(["sweep", str(tmp_path / "bad0.yaml"), "--out", str(tmp_path / "o")]) == 2
    assert not (tmp_path / "o").exists()


def test_grids_lists_and_seeded_random_samples():
    """Lists and grids cross; random keys are drawn jointly `samples` times from `seed`, so the
    same study gives the same runs and run ids."""
    study = {"case": "hydrostatic", "vary": {"solver": ["dfsph", "wcsph"],
                                             "cfl_factor": {"grid": [0.1, 0.4, 4]},
                                             "viscosity": {"random": [1e-6, 1e-4], "log": True}},
             "samples": 3, "seed": 7}
    runs = load_study(study)["runs"]
    assert len(runs) == 2 * 4 * 3
    assert sorted({r["overrides"]["cfl_factor"] for r in runs}) == [0.1, 0.2, 0.3, 0.4]
    viscosities = sorted({r["overrides"]["viscosity"] for r in runs})
    assert len(viscosities) == 3 and all(1e-6 <= v <= 1e-4 for v in viscosities)
    assert [run_id(r) for r in load_study(study)["runs"]] == [run_id(r) for r in runs]
    assert len({run_id(r) for r in runs}) == len(runs)
    other = load_study({**study, "seed": 8})["runs"]
    assert sorted({r["overrides"]["viscosity"] for r in other}) != viscosities


def test_local_cluster_of_two_workers_gives_the_serial_figures(serial, tmp_path):
    """The same study on a LocalCluster of two single-threaded workers (NUMBA_NUM_THREADS=1 each)
    gives the serial run's figures exactly, with every row's machine, revision and wall time."""
    result = sweep(_write(tmp_path, TINY), out=tmp_path / "out", scheduler="local", workers=2,
                   log=lambda *a, **k: None)
    assert "LocalCluster, 2 worker processes" in result["scheduler"]
    assert len(result["rows"]) == 4 and all(r["status"] == "ok" for r in result["rows"])
    assert _figures(result) == _figures(serial)
    assert {r["numba_threads"] for r in result["rows"]} == {1}
    assert len({r["pid"] for r in result["rows"]}) == 2 and os.getpid() not in {
        r["pid"] for r in result["rows"]}
    for r in result["rows"]:
        assert "1 Numba threads" in r["machine"] and r["task_wall_s"] > 0 and r["wall_s"] > 0
        assert len(r["git_revision"]) == 40 or r["git_revision"] == "unknown"
    summary = (tmp_path / "out" / "summary.md").read_text()
    assert "4 runs: 4 ok, 0 failed" in summary and "| artificial_viscosity | cfl_factor |" in summary
    assert (tmp_path / "out" / "plot_error.png").stat().st_size > 1000


def test_the_command_s_local_cluster_runs_each_run_on_one_numba_thread(tmp_path):
    """`bench sweep` as a command: its module imports numba in each worker before the cluster's
    environment applies, yet every run gets one Numba thread (two runs never share two cores)."""
    study = {**TINY, "vary": {"cfl_factor": [0.2, 0.3]}}
    env = dict(os.environ)
    env.pop("NUMBA_NUM_THREADS", None)
    subprocess.run([sys.executable, "-m", "sph_ros.bench.cli", "sweep", str(_write(tmp_path, study)),
                    "--out", str(tmp_path / "out"), "--workers", "2"], check=True, env=env,
                   capture_output=True, timeout=300)
    rows = read_results(tmp_path / "out" / "results.csv")
    assert len(rows) == 2 and {r["status"] for r in rows} == {"ok"}
    assert {int(r["numba_threads"]) for r in rows} == {1}


def test_a_run_that_blows_up_is_recorded_and_the_sweep_goes_on(tmp_path):
    """The seed's model with C = 500 and no viscosity blows up in its first step: that run is
    recorded as failed with its message, the others finish."""
    study = {"case": "hydrostatic", "solver": "muller2003", "resolution": 6,
             "options": {"duration": 0.2, "ramp": 0.1}, "overrides": {"viscosity": 0.0},
             "vary": {"gas_constant": [500.0, 3.0]}}
    lines = []
    result = sweep(_write(tmp_path, study), out=tmp_path / "out", scheduler="none",
                   log=lambda line, **_: lines.append(line))
    by_constant = {r["vary.gas_constant"]: r for r in result["rows"]}
    assert by_constant[500.0]["status"] == "failed"
    assert "SimulationUnstable" in by_constant[500.0]["message"]
    assert "speed_of_sound" in by_constant[500.0]["message"]
    assert by_constant[3.0]["status"] == "ok" and by_constant[3.0]["error"] > 0
    assert any("[1/2]" in line and "FAILED" in line for line in lines)
    assert any("[2/2]" in line and "1 failed" in line for line in lines)
    with open(tmp_path / "out" / "results.csv") as handle:
        assert [row["status"] for row in csv.DictReader(handle)] == ["failed", "ok"]
    summary = (tmp_path / "out" / "summary.md").read_text()
    assert "## Runs that failed" in summary and "speed_of_sound" in summary


def test_resume_skips_the_finished_runs(serial, tmp_path):
    """A sweep run again into the same folder runs only what its results do not hold: the run an
    interruption lost, and the runs a longer study adds."""
    out = tmp_path / "out"
    out.mkdir()
    rows = read_results(serial["out"] / "results.csv")
    with open(serial["out"] / "results.csv") as handle:
        text = handle.read().splitlines()
    (out / "results.csv").write_text("\n".join(text[:-1]) + "\n")  # the last run was lost
    longer = {**TINY, "vary": {**TINY["vary"], "artificial_viscosity": [0.0, 0.02, 0.04]}}
    result = sweep(_write(tmp_path, longer), out=out, scheduler="none", log=lambda *a, **k: None)
    assert sorted(result["executed"]) == sorted([rows[-1]["run_id"]] + [
        run_id(s) for s in load_study(longer)["runs"] if s["overrides"]["artificial_viscosity"] == 0.04])
    assert len(result["executed"]) == 3 and len(result["skipped"]) == 3
    again = read_results(out / "results.csv")
    assert len(again) == 6
    # the three finished runs were not run again: their timings are the first sweep's
    before = {r["run_id"]: r["wall_s"] for r in rows[:-1]}
    assert {r["run_id"]: r["wall_s"] for r in again if r["run_id"] in before} == before
    # and a third sweep runs nothing
    assert sweep(_write(tmp_path, longer), out=out, scheduler="none",
                 log=lambda *a, **k: None)["executed"] == []


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_scheduler_started_apart_runs_the_same_study(serial, tmp_path):
    """`dask scheduler` and two `dask worker` processes on 127.0.0.1, started apart: the same study
    through --scheduler ADDRESS gives the serial figures."""
    dask = Path(sys.executable).with_name("dask")
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    processes = []
    try:
        processes.append(subprocess.Popen(
            [str(dask), "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        for _ in range(2):
            processes.append(subprocess.Popen(
                [str(dask), "worker", address, "--host", "127.0.0.1", "--nthreads", "1",
                 "--no-dashboard", "--nworkers", "1"], env=env, cwd=tmp_path,
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        from distributed import Client

        deadline = time.monotonic() + 60
        while True:  # the scheduler takes a moment to listen
            try:
                with Client(address, timeout="5s") as client:
                    client.wait_for_workers(2, timeout=60)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.5)
        assert cli.main(["sweep", str(_write(tmp_path, TINY)), "--scheduler", address,
                         "--out", str(tmp_path / "out")]) == 0
        rows = read_results(tmp_path / "out" / "results.csv")
        assert {r["run_id"]: {k: r[k] for k in FIGURES} for r in rows} == _figures(serial)
        assert len({r["pid"] for r in rows}) == 2 and {r["numba_threads"] for r in rows} == {1}
        assert f"scheduler {address}, 2 workers" in (tmp_path / "out" / "summary.md").read_text()
    finally:
        for process in reversed(processes):
            process.terminate()
        for process in processes:
            try:
                process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()


def test_the_report_runs_are_the_shipped_study_files():
    """`bench report`'s runs are the study files in config/studies, kept to the cases and solvers
    asked for; a quick report asked for a robot case takes its smallest plain runs from the full
    report's file."""
    from sph_ros.bench.report import report_study, study_path

    for quick in (True, False):
        study = report_study(quick=quick)
        assert study["source"] == str(study_path(quick))
        assert study["runs"] == load_study(study_path(quick))["runs"]
    picked = report_study(quick=True, solvers=["dfsph"], cases=["dam_break", "settled_load"])
    assert [(r["case"], r["resolution"], r["overrides"]) for r in picked["runs"]] == [
        ("dam_break", 10, {}), ("dam_break", 16, {}), ("dam_break", 24, {}),
        ("settled_load", 10, {})]
    with pytest.raises(ValueError, match="no run of the report"):
        report_study(quick=True, solvers=["wcsph"], cases=["settled_load"])


def test_bench_report_is_a_sweep(tmp_path, capsys):
    """`bench report` runs through the sweep: its table, the sweep's results and resume."""
    out = tmp_path / "report"
    arguments = ["report", "--quick", "--case", "hydrostatic", "--solver", "dfsph", "--scheduler",
                 "none", "--out", str(out)]
    assert cli.main(arguments) == 0
    table = (out / "table.md").read_text()
    assert table.count("| hydrostatic | dfsph |") == 1 and "Runs: serial, in this process" in table
    (row,) = read_results(out / "results.csv")
    assert row["status"] == "ok" and row["case"] == "hydrostatic" and row["resolution"] == 10
    with open(out / "runs.csv") as handle:
        (report_row,) = list(csv.DictReader(handle))
    assert float(report_row["error"]) == row["error"] and report_row["kernel"] == row["kernel"]
    capsys.readouterr()
    assert cli.main(arguments) == 0  # a second time: nothing to run, the same table
    assert "0 runs to do, 1 already in" in capsys.readouterr().out
    assert (out / "table.md").read_text().count("| hydrostatic | dfsph |") == 1


def test_every_shipped_study_file_loads():
    """The study files in config/studies (the README's examples, the report's) load."""
    from sph_ros.scene.loader import config_dir

    paths = sorted((config_dir() / "studies").glob("*.yaml"))
    assert len(paths) >= 4
    for path in paths:
        assert load_study(path)["runs"], path
    assert len(load_study(config_dir() / "studies" / "tilted_tank.yaml")["runs"]) == 8


def test_the_readme_example_is_the_shipped_study_file():
    """The README's example study is config/studies/tilted_tank.yaml, key for key."""
    import re

    from sph_ros.scene.loader import config_dir

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    section = readme[readme.index("## Studies"):]
    (block,) = re.findall(r"```yaml\n(.*?)```", section[:section.index("\n## ", 5)], re.S)
    shipped = config_dir() / "studies" / "tilted_tank.yaml"
    assert yaml.safe_load(block) == yaml.safe_load(shipped.read_text())


def test_a_container_schedule_drives_the_scene_through_the_pose_tracker(tmp_path):
    """A study's `container` poses reach the liquid as sim_node's container_pose does: a tank held
    rolled by 10 deg pushes its container as the same roll given as a gravity schedule does (both
    the weight turned into the container frame, R^T g, along -y); a pick-and-place move varied over
    its peak acceleration runs one run per value, and the harder move sloshes more."""
    import math

    base = {"scene": "tank", "solver": "dfsph", "duration": 1.0, "measure": ["force", "liquid"],
            "overrides": {"particle_spacing": 0.025}}
    results = {}
    for name, schedule in (("gravity", {"gravity": {"tilt_deg": 10, "axis": "x", "ramp": 0.3}}),
                           ("pose", {"container": {"roll": 10}}),
                           ("move", {"container": {"pick_place": 0.1, "start": 0.2},
                                     "vary": {"container.peak_acceleration": [1, 8]}})):
        path = _write(tmp_path, {**base, **schedule, "name": name}, f"{name}.yaml")
        results[name] = sweep(path, out=tmp_path / name, scheduler="none",
                              log=lambda *a, **k: None)["rows"]
    (gravity,), (pose,) = results["gravity"], results["pose"]
    for row in (gravity, pose):
        assert row["status"] == "ok", row["message"]
        weight = math.hypot(row["force_y"], row["force_z"])
        assert row["force_y"] / weight == pytest.approx(-math.sin(math.radians(10)), abs=0.02)
        assert row["force_error"] < 0.03
    assert pose["force_y"] == pytest.approx(gravity["force_y"], rel=0.03)
    assert pose["center_y"] < 0.0 and gravity["center_y"] < 0.0  # the liquid ran down towards -y
    moves = sorted(results["move"], key=lambda r: r["vary.container.peak_acceleration"])
    assert [r["vary.container.peak_acceleration"] for r in moves] == [1, 8]
    assert all(r["status"] == "ok" for r in moves)
    # after the move the liquid sloshes along x, pushing its container off M g_b, harder after
    # the harder move
    assert moves[1]["force_error"] > moves[0]["force_error"]
