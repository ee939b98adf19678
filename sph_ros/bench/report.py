"""The speed-against-error report: every validation case for every solver at several resolutions (and
time-step factors), written to a results folder as runs.csv, table.md and one log-log PNG per case
(error against wall seconds per simulated second, one series per solver, the Pareto front marked).

    bench report [--quick] [--out results]
"""
import csv
import json
import math
import time
from pathlib import Path

from ..scene.schema import SCHEMA
from ..simulation import SimulationUnstable
from .cases import SLOSH_DEPTH, SOLVERS, run_case
from .machine import summary as machine_summary

# (case, solver, resolution, overrides, label): resolutions are particles per depth (hydrostatic,
# sloshing) or per column side a (dam break).
QUICK_RESOLUTIONS = {"hydrostatic": (10,), "dam_break": (10, 16, 24), "sloshing": (10,)}
FULL_RESOLUTIONS = {"hydrostatic": (10, 20), "dam_break": (10, 16, 24, 32, 48), "sloshing": (10, 20)}
# The robot-in-the-loop cases (bench/robot_cases.py; particles per depth, per cup radius for the
# spun cylinder): in the quick report only with --case, and in the full one with the solvers of
# ROBOT_SOLVERS (wcsph's acoustic steps make the 10 s surge and the 5.8 s sway an hour each).
ROBOT_RESOLUTIONS = {"settled_load": (10, 20), "spun_cylinder": (10, 12), "swayed_tank": (10, 20),
                     "faltinsen_surge": (15, 20)}
ROBOT_SOLVERS = ("dfsph", "pbf")
# variants at one resolution (full report, the adaptive solvers that take every value the variant
# sets, or only those named): time-step factors, kernels, artificial viscosity, the seed's wall rule
# instead of wall particles, and dfsph's
# sloshing tank at 30 layers with Wendland C2 over 3 spacings: at the default 2 spacings the
# frequency error climbs to a plateau as the tank is refined, and a wider support removes it
# (docs/sloshing_study.md, section 10)
VARIANTS = [
    ("dam_break", 16, {"cfl_factor": 0.1}), ("dam_break", 16, {"cfl_factor": 0.4}),
    ("dam_break", 16, {"kernel": "wendland_c2"}), ("dam_break", 16, {"kernel": "muller2003"}),
    ("dam_break", 16, {"artificial_viscosity": 0.03}),
    ("hydrostatic", 10, {"boundary": "collision"}, ("wcsph",)),  # dfsph and pbf refuse it (loader)
    ("sloshing", 10, {"artificial_viscosity": 0.03}),
    ("sloshing", 30, {"kernel": "wendland_c2", "effective_radius": round(3 * SLOSH_DEPTH / 30, 9)},
     ("dfsph",)),
]

VARIANT_KEYS = ("cfl_factor", "kernel", "artificial_viscosity", "boundary", "effective_radius")
COLUMNS = ("case", "solver", "kernel", "boundary", "particles", "spacing", "resolution", "dt_mode",
           "wall_s", "sim_s", "rtf", "wall_per_sim_s", "compile_s", "steps", "error", "error_metric",
           "density_error_avg", "density_error_max", "compression_avg", "compression_max",
           "metrics", "overrides")


def takes(solver, overrides):
    """Whether `solver`'s scenes accept every value of `overrides`: a key the schema fixes for it
    (Key.fixed_for, e.g. pbf's artificial_viscosity) takes its one value only, so a variant that
    sets another would be refused by the loader rather than measured."""
    for name, value in overrides.items():
        key = SCHEMA.get(name)
        if key is not None and solver in key.fixed_for and value != key.per_solver[solver]:
            return False
    return True


def plan(quick=False, solvers=SOLVERS, cases=None):
    """The list of runs (case, solver, resolution, overrides) of the report."""
    resolutions = dict(QUICK_RESOLUTIONS if quick else FULL_RESOLUTIONS)
    if not quick or cases:
        resolutions.update({case: levels[:1] if quick else levels
                            for case, levels in ROBOT_RESOLUTIONS.items()})
    runs = []
    for case, levels in resolutions.items():
        if cases and case not in cases:
            continue
        for solver in solvers:
            if case in ROBOT_RESOLUTIONS and solver not in ROBOT_SOLVERS and not cases:
                continue
            for resolution in levels:
                runs.append((case, solver, resolution, {}))
            # variants are the adaptive solvers' (the seed's fixed-step model has none)
            if not quick and SCHEMA["adaptive_time_step"].per_solver[solver]:
                runs += [(case, solver, level, dict(extra)) for name, level, extra, *only in VARIANTS
                         if name == case and solver in (only[0] if only else (solver,))
                         and takes(solver, extra)]
    return runs


def run_plan(runs, log=print, unstable=None):
    """Run each (case, solver, resolution, overrides); a run that blows up (`SimulationUnstable`)
    is logged and appended to `unstable` as (case, solver, resolution, overrides, reason) instead
    of ending the report."""
    results = []
    for case, solver, resolution, overrides in runs:
        started = time.perf_counter()
        try:
            result = run_case(case, solver, resolution, dict(overrides))
        except SimulationUnstable as error:
            log(f"{case:<12} {solver:<11} res {resolution:>3} {overrides or ''} blew up: {error}",
                flush=True)
            if unstable is not None:
                unstable.append((case, solver, resolution, dict(overrides), str(error)))
            continue
        result["resolution"] = resolution
        result["wall_per_sim_s"] = result["wall_s"] / result["sim_s"]
        results.append(result)
        log(f"{case:<12} {solver:<11} res {resolution:>3} {result['particles']:>6} particles "
            f"{result['dt_mode']:<17} error {result['error']:.4f} ({result['error_metric']})  "
            f"rtf {result['rtf']:.3f}  ({time.perf_counter() - started:.0f} s with build and compile)",
            flush=True)
    return results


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
    axes.set_xlabel("wall seconds per simulated second (2 cores)")
    axes.set_ylabel(runs[0]["error_metric"].replace("_", " "))
    axes.set_title(f"{case}: error against cost (hollow: variants at one resolution)")
    axes.grid(True, which="both", alpha=0.3)
    axes.legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)
    return True


def write_report(results, folder, elapsed_s=None, quick=False, unstable=()):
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
              "(docs/robot_loop_validation.md). Compression = "
              "max(rho - rho_0, 0) / rho_0 over the run. Wall time excludes the first step "
              "(compilation); rtf = simulated seconds per wall second.\n\n")
    if elapsed_s is not None:
        header += f"The report took {elapsed_s / 60:.1f} minutes.\n\n"
    header += f"Machine: {machine_summary()}.\n\n"
    failures = "".join(f"- {case} {solver} res {resolution} {overrides or ''}: {reason}\n"
                       for case, solver, resolution, overrides, reason in unstable)
    if failures:
        failures = "\n## Runs that blew up (not in the table)\n\n" + failures
    (folder / "table.md").write_text(header + markdown_table(results) + failures)
    plots = [case for case in ("hydrostatic", "dam_break", "sloshing", *ROBOT_RESOLUTIONS)
             if plot_case(results, case, folder / f"{case}.png")]
    return plots
