"""The speed-against-error report: every validation case for every solver at several resolutions (and
time-step factors), written to a results folder as runs.csv, table.md and one log-log PNG per case
(error against wall seconds per simulated second, one series per solver, the Pareto front marked).

    bench report [--quick] [--out results] [--scheduler local|ADDRESS|none]

Its runs are the study files config/studies/report.yaml and report_quick.yaml, run by `bench sweep`'s
machinery (bench/sweep.py): the runs' own results.csv sits beside the report's files, and a report
run again into the same folder resumes."""
import csv
import json
import math
from pathlib import Path

from .machine import describe as machine_describe
from .machine import summary as machine_summary

VARIANT_KEYS = ("cfl_factor", "kernel", "artificial_viscosity", "boundary", "effective_radius")
COLUMNS = ("case", "solver", "kernel", "boundary", "particles", "spacing", "resolution", "dt_mode",
           "wall_s", "sim_s", "rtf", "wall_per_sim_s", "compile_s", "steps", "error", "error_metric",
           "density_error_avg", "density_error_max", "compression_avg", "compression_max",
           "metrics", "overrides")


# The report's runs are study files shipped with the package (config/studies/), run by `bench
# sweep`'s machinery so that the report runs on a LocalCluster or any Dask scheduler.
STUDY_FILES = {True: "report_quick.yaml", False: "report.yaml"}


def study_path(quick=False):
    from ..scene.loader import config_dir

    return config_dir() / "studies" / STUDY_FILES[bool(quick)]


def report_study(quick=False, solvers=None, cases=None):
    """The report's study (bench/sweep.py `load_study`) from the shipped file, keeping the runs of
    the solvers and cases asked for. A quick report asked for a case its file lacks (the robot
    cases) takes that case's smallest plain run per solver from the full report's file."""
    from .sweep import load_study

    study = load_study(study_path(quick))
    runs = study["runs"]
    if quick and cases:
        present = {r["case"] for r in runs}
        smallest = {}
        for r in load_study(study_path(False))["runs"]:
            key = (r["case"], r["solver"])
            if r["case"] in cases and r["case"] not in present and not r["overrides"] and (
                    key not in smallest or r["resolution"] < smallest[key]["resolution"]):
                smallest[key] = r
        runs = runs + list(smallest.values())
    study["runs"] = [r for r in runs if (not cases or r["case"] in cases)
                     and (solvers is None or r["solver"] in solvers)]
    if not study["runs"]:
        raise ValueError(f"{study['source']}: no run of the report is for the cases "
                         f"{', '.join(cases or ['(all)'])} and solvers "
                         f"{', '.join(solvers or ['(all)'])}")
    return study


def plan(quick=False, solvers=None, cases=None):
    """The report's runs as (case, solver, resolution, overrides)."""
    return [(r["case"], r["solver"], r["resolution"], r["overrides"])
            for r in report_study(quick, solvers, cases)["runs"]]


def sweep_rows_to_results(rows, study_runs):
    """The sweep's rows as `run_case` results in the study's order (write_report's input), and its
    failed runs as (case, solver, resolution, overrides, message)."""
    from .sweep import run_id

    order = {run_id(settings): i for i, settings in enumerate(study_runs)}
    results, unstable = [], []
    for row in sorted(rows, key=lambda r: order.get(r["run_id"], len(order))):
        settings = json.loads(row["settings"])
        if row["status"] != "ok":
            unstable.append((settings["case"], settings["solver"], settings["resolution"],
                             settings["overrides"], row["message"]))
            continue
        result = {key: row.get(key) for key in COLUMNS if key not in ("metrics", "overrides")}
        result["resolution"] = settings["resolution"]
        result["metrics"] = {k[len("metric."):]: v for k, v in row.items()
                             if k.startswith("metric.") and v not in ("", None)}
        result["overrides"] = settings["overrides"]
        result["numba_threads"] = row.get("numba_threads")
        results.append(result)
    return results, unstable


def pareto_front(points):
    """Indices of the points (cost, error) that no other point beats in both (lower is better)."""
    order = sorted(range(len(points)), key=lambda i: (points[i][0], points[i][1]))
    front = []
    best = math.inf
    for i in order:
        if points[i][1] < best:
            front.append(i)
            best = points[i][1]
    return front


def write_csv(results, path):
    with open(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=COLUMNS)
        writer.writeheader()
        for r in results:
            row = {key: r.get(key) for key in COLUMNS}
            row["metrics"] = json.dumps(r["metrics"], sort_keys=True)
            row["overrides"] = json.dumps({k: v for k, v in r["overrides"].items()
                                           if k in VARIANT_KEYS})
            writer.writerow(row)


def markdown_table(results):
    """One row per run: case, solver, particles, dt mode, error (metric), density error, rtf."""
    lines = ["| case | solver | variant | particles | dt | error | metric | other errors "
             "| compression avg / max | wall s per sim s | rtf |",
             "|---|---|---|---:|---|---:|---|---|---|---:|---:|"]
    for r in results:
        m = r["metrics"]
        if r["case"] == "hydrostatic":
            other = (f"slope {m['pressure_slope_error']:.3f}, L2 {m['profile_l2_error']:.3f}, "
                     f"level {m['surface_height_error']:.3f}, v {m['spurious_speed']:.3f}")
        elif r["case"] == "dam_break":
            other = (f"unshifted {m['front_error']:.3f} (shift {m['front_shift']:+.2f}), "
                     f"height {m['height_error']:.3f}")
        elif r["case"] == "sloshing":
            other = f"damping {m['damping_ratio']:.3f}, omega {m['omega_sim']:.3f}/{m['omega_linear']:.3f}"
        elif r["case"] == "cube_to_sphere":
            other = (f"start {m['corner_excess_start']:.3f}, half time {m['half_time']:.4f} s, "
                     f"gyration {m['gyration_ratio']:.3f}")
        elif r["case"] == "laplace_droplet":
            other = (f"sigma {m['sigma_effective']:.4f} N/m, raw {m['raw_laplace_error']:.2f}, "
                     f"offset {m['offset_pressure']:.0f} Pa")
        else:
            other = robot_errors(r["case"], m)
        variant = ", ".join(f"{k} {v}" for k, v in r["overrides"].items() if k in VARIANT_KEYS and
                            k != "cfl_factor") or "default"  # the cfl factor shows in the dt column
        lines.append(
            f"| {r['case']} | {r['solver']} | {variant} | {r['particles']} | {r['dt_mode']} | {r['error']:.4f} | "
            f"{r['error_metric']} | {other} | {r['compression_avg']:.4f} / {r['compression_max']:.4f} | "
            f"{r['wall_per_sim_s']:.2f} | {r['rtf']:.3f} |")
    return "\n".join(lines) + "\n"


def robot_errors(case, m):
    """The other errors of a robot-in-the-loop case, for the table."""
    if case == "settled_load":
        return (f"force {m['force_error']:.4f}, vertical {m['vertical_force_error']:.4f}, "
                f"balance {m['balance_error']:.4f}")
    if case == "spun_cylinder":
        off = f", frame off {m['frame_off_rms']:.3f}" if "frame_off_rms" in m else ""
        return (f"interior {m['interior_rms_error']:.3f}, rise fit {m['rise_fit_error']:+.3f}, "
                f"wall ring {m['wall_ring_misfit_mm']:+.1f} mm{off}")
    if case == "swayed_tank":
        return (f"phase {m['phase_error_deg']:+.1f} deg, slosh part {m['slosh_part_error']:+.3f}, "
                f"free omega {m['free_omega']:.2f}/{m['omega_linear']:.2f}")
    if case == "faltinsen_surge":
        return (f"first crest {m['first_crest_error']:+.3f}, trough {m['first_trough_error']:+.3f}, "
                f"strip {m['strip_rms_error']:.3f}")
    return ""


def _variant(result):
    """'cfl 0.4', 'wendland_c2', ...: how a run differs from its solver's defaults ('' if not)."""
    names = {"cfl_factor": "cfl", "kernel": "", "artificial_viscosity": "alpha", "boundary": "walls",
             "effective_radius": "h"}
    return ", ".join(f"{names[k]} {v}".strip() for k, v in r_items(result) if k in names)


def r_items(result):
    return sorted((k, v) for k, v in result.get("overrides", {}).items() if k in VARIANT_KEYS)


def plot_case(results, case, path):
    """Error against wall seconds per simulated second, log-log, per solver; Pareto front marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = [r for r in results if r["case"] == case and r["error"] > 0 and math.isfinite(r["error"])]
    if not runs:
        return False
    figure, axes = plt.subplots(figsize=(6.4, 4.4))
    markers = {"muller2003": "s", "wcsph": "o", "dfsph": "^", "pbf": "D"}
    for solver in sorted({r["solver"] for r in runs}):
        mine = sorted((r for r in runs if r["solver"] == solver and not _variant(r)),
                      key=lambda r: r["wall_per_sim_s"])
        line, = axes.plot([r["wall_per_sim_s"] for r in mine], [r["error"] for r in mine],
                          marker=markers.get(solver, "o"), linestyle="-", label=solver)
        for r in mine:
            axes.annotate(str(r["particles"]), (r["wall_per_sim_s"], r["error"]), fontsize=6,
                          textcoords="offset points", xytext=(3, 3))
        for r in (r for r in runs if r["solver"] == solver and _variant(r)):
            axes.plot([r["wall_per_sim_s"]], [r["error"]], marker=markers.get(solver, "o"),
                      linestyle="none", markerfacecolor="none", color=line.get_color())
            axes.annotate(_variant(r), (r["wall_per_sim_s"], r["error"]), fontsize=5,
                          textcoords="offset points", xytext=(3, -7), color=line.get_color())
    points = [(r["wall_per_sim_s"], r["error"]) for r in runs]
    front = sorted(pareto_front(points), key=lambda i: points[i][0])
    axes.plot([points[i][0] for i in front], [points[i][1] for i in front], color="black",
              linestyle="--", linewidth=1.0, marker="o", markerfacecolor="none", markersize=11,
              label="Pareto front")
    axes.set_xscale("log")
    axes.set_yscale("log")
    from matplotlib.ticker import NullFormatter

    axes.xaxis.set_minor_formatter(NullFormatter())
    axes.yaxis.set_minor_formatter(NullFormatter())
    threads = {r.get("numba_threads") for r in runs} - {None, ""}
    axes.set_xlabel("wall seconds per simulated second (" + (
        f"{', '.join(str(t) for t in sorted(threads))} Numba threads per run)" if threads
        else f"{machine_describe()['numba_threads']} Numba threads)"))
    axes.set_ylabel(runs[0]["error_metric"].replace("_", " "))
    axes.set_title(f"{case}: error against cost (hollow: variants at one resolution)")
    axes.grid(True, which="both", alpha=0.3)
    axes.legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)
    return True


def write_report(results, folder, elapsed_s=None, quick=False, unstable=(), scheduler=None):
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    write_csv(results, folder / "runs.csv")
    header = (f"# Speed against error ({'quick' if quick else 'full'} report)\n\n"
              "Errors: hydrostatic = bottom-pressure error of the interior profile fit; dam_break = "
              "mean relative front error against Martin & Moyce (1952) over 0 < T <= 3 with the best "
              "time shift; sloshing = first-mode frequency error against linear theory; settled_load = "
              "torque error against the tilted liquid's analytic centre; spun_cylinder = RMS surface "
              "error over the paraboloid's rise; swayed_tank = force amplitude error against linear "
              "theory; faltinsen_surge = RMS elevation error over the wave height "
              "(docs/robot_loop_validation.md); cube_to_sphere = the corners' excess over the "
              "sphere at the end; laplace_droplet = error of the sigma that two drops' inner "
              "pressures give by Laplace's law (docs/surface_tension.md). Compression = "
              "max(rho - rho_0, 0) / rho_0 over the run. Wall time excludes the first step "
              "(compilation); rtf = simulated seconds per wall second.\n\n")
    if elapsed_s is not None:
        header += f"The report took {elapsed_s / 60:.1f} minutes.\n\n"
    header += f"Machine: {machine_summary()}.\n\n"
    if scheduler:
        header += f"Runs: {scheduler}.\n\n"
    failures = "".join(f"- {case} {solver} res {resolution} {overrides or ''}: {reason}\n"
                       for case, solver, resolution, overrides, reason in unstable)
    if failures:
        failures = "\n## Runs that failed or blew up (not in the table)\n\n" + failures
    (folder / "table.md").write_text(header + markdown_table(results) + failures)
    plots = [case for case in dict.fromkeys(r["case"] for r in results)
             if plot_case(results, case, folder / f"{case}.png")]
    return plots
