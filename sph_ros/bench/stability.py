"""`bench stability`: the shipped scenes x solvers x hard cases (bench/hard_cases.py), each cell run
with the guard on at a small resolution, printed as a Markdown table or as JSON.

    bench stability                                  # the whole matrix
    bench stability --scenes tank glass --solvers dfsph --cases flip_3g shock
    bench stability --json --long-steps 2000 > stability.json   # a shorter long_tilt

Every cell is run even when others crash: a crash is an outcome of its cell. Cases that do not
apply to a scene are listed as skipped with the reason.
"""
import json
import sys
import time

from ..scene.schema import SOLVERS  # every solver a scene may name: a new one joins the matrix
from . import machine
from .hard_cases import CASE_NAMES, LONG_STEPS, make_cases, run_hard_case

SCENES = ("tank", "glass", "l_tank", "sealed_tank", "bottle")
# particle_spacing (m) of each scene in the matrix: a cell takes seconds. A scene not listed runs
# at its own spacing.
SPACINGS = {"tank": 0.02, "glass": 0.008, "l_tank": 0.0125, "sealed_tank": 0.02, "bottle": 0.008}
OWN = "the scene's own"
COLUMNS = ("scene", "solver", "case", "outcome", "rollbacks", "leaked", "spilled", "max_speed",
           "max_density_error", "wall_s")


def _split(values, known, what):
    """Names from repeatable, comma-separated options, each checked against `known`."""
    if not values:
        return tuple(known)
    names = [name for value in values for name in value.split(",") if name]
    unknown = [name for name in names if name not in known]
    if unknown:
        raise ValueError(f"bench stability: unknown {what} {unknown[0]!r}; allowed: "
                         f"{', '.join(known)}")
    return tuple(dict.fromkeys(names))


def spacings(options, scale=1.0):
    """particle_spacing per scene: SPACINGS times `scale`, then the `--spacing` options ('0.01' for
    every scene, 'tank=0.01' for one)."""
    table = {scene: (value * scale if value is not None else None)
             for scene, value in SPACINGS.items()}
    for option in options or []:
        scene, sep, value = option.rpartition("=")
        try:
            number = float(value)
        except ValueError:
            raise ValueError(f"bench stability: --spacing {option!r}: {value!r} is not a number; "
                             "allowed: METRES or SCENE=METRES") from None
        if number <= 0.0:
            raise ValueError(f"bench stability: --spacing {option!r}: must be > 0 (m)")
        if sep:
            table[scene] = number
        else:
            table = {name: number for name in table}
    return table


def cells(scenes, solvers, cases):
    """(scene, solver, case) in the order they run: scene by scene, solver by solver."""
    return [(scene, solver, case) for scene in scenes for solver in solvers for case in cases]


def _cell(value, column):
    if column in ("max_speed",):
        return f"{value:.3g}"
    if column == "max_density_error":
        return f"{value:.3f}"
    if column == "wall_s":
        return f"{value:.1f}"
    return str(value)


def table_header():
    return ("| " + " | ".join(COLUMNS) + " | reason |\n"
            + "|" + "|".join("---" for _ in range(len(COLUMNS) + 1)) + "|")


def table_row(result, reason_width=120):
    reason = " ".join(str(result.get("reason", "")).split()).replace("|", "/")
    if len(reason) > reason_width:
        reason = reason[:reason_width - 3] + "..."
    return "| " + " | ".join(_cell(result[c], c) for c in COLUMNS) + f" | {reason} |"


def run_matrix(scenes, solvers, cases, spacing_table, long_steps=LONG_STEPS, guard=True, log=None):
    """Every cell's result (hard_cases.run_hard_case), `log(result)` after each."""
    results = []
    for scene, solver, case in cells(scenes, solvers, cases):
        result = run_hard_case(make_cases(long_steps)[case], scene, solver,
                               spacing=spacing_table.get(scene), guard=guard, long_steps=long_steps)
        results.append(result)
        if log is not None:
            log(result)
    return results


def summary(results):
    """Outcome counts over the cells, e.g. {'ok': 20, 'rolled back': 3, 'skipped': 4}."""
    counts = {}
    for result in results:
        counts[result["outcome"]] = counts.get(result["outcome"], 0) + 1
    return counts


def main(arguments):
    """The `bench stability` command (arguments from cli.py)."""
    try:
        scenes = _split(arguments.scenes, SCENES, "scene")
        solvers = _split(arguments.solvers, SOLVERS, "solver")
        cases = _split(arguments.cases, CASE_NAMES, "case")
        spacing_table = spacings(arguments.spacing, arguments.scale)
    except ValueError as error:
        print(error, file=sys.stderr)
        return 2
    host = machine.describe()
    started = time.perf_counter()

    def log(result):  # with --json, each row goes to stderr as the run goes
        print(table_row(result), file=sys.stderr if arguments.json else sys.stdout, flush=True)

    if not arguments.json:
        print(f"machine: {machine.summary(host)}")
        print(f"guard {'on' if arguments.guard else 'off'}, spacing (m): "
              + ", ".join(f"{s} {spacing_table.get(s) or OWN}" for s in scenes)
              + f", long_tilt {arguments.long_steps} steps", flush=True)
        print(table_header(), flush=True)
    results = run_matrix(scenes, solvers, cases, spacing_table, arguments.long_steps,
                         arguments.guard, log)
    elapsed = time.perf_counter() - started
    counts = summary(results)
    if arguments.json:
        print(json.dumps({"cases": results, "machine": host, "guard": arguments.guard,
                          "spacing": {s: spacing_table.get(s) for s in scenes},
                          "long_steps": arguments.long_steps, "outcomes": counts,
                          "wall_s": elapsed}, default=float))
    else:
        print(f"{len(results)} cells in {elapsed / 60:.1f} min: "
              + ", ".join(f"{count} {outcome}" for outcome, count in counts.items()), flush=True)
    return 0


def add_parser(commands):
    """The `stability` subcommand's options."""
    sub = commands.add_parser("stability", help="hard cases x scenes x solvers with the guard on: "
                                                "outcome, rollbacks, leaked, spilled per cell")
    sub.add_argument("--json", action="store_true",
                     help="print one JSON object {cases: [{scene, solver, case, outcome, rollbacks, "
                          "leaked, spilled, max_speed, max_density_error, wall_s, reason, "
                          "figures}], machine, ...}")
    sub.add_argument("--scenes", nargs="+", metavar="SCENE",
                     help=f"only these scenes (default: {' '.join(SCENES)})")
    sub.add_argument("--solvers", nargs="+", metavar="SOLVER",
                     help=f"only these solvers (default: {' '.join(SOLVERS)})")
    sub.add_argument("--cases", nargs="+", metavar="CASE",
                     help=f"only these cases (default: {' '.join(CASE_NAMES)})")
    sub.add_argument("--spacing", action="append", metavar="[SCENE=]METRES",
                     help="particle_spacing for every scene, or SCENE=METRES for one (repeatable)")
    sub.add_argument("--scale", type=float, default=1.0,
                     help="factor on the matrix's spacings (default 1; 0.5: 8x the particles)")
    sub.add_argument("--long-steps", type=int, default=LONG_STEPS,
                     help=f"solver steps of the long_tilt case (default {LONG_STEPS})")
    sub.add_argument("--no-guard", dest="guard", action="store_false",
                     help="run with the guard off (a blow-up is then a crash)")
    sub.set_defaults(run=main)
    return sub
