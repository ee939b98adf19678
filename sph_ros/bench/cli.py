"""`bench`: speed and accuracy figures of the SPH core, printed (never asserted by timing tests)."""
import argparse
import json
import sys

from ..simulation import SimulationUnstable
from . import machine
from .speed import SPEED_CASES, TERM_CASES, measure_speed

DEFAULT_MESSAGE_COUNTS = (10_000, 100_000)
# the small resolutions of `bench accuracy` (those the validation tests run too)
ACCURACY_RESOLUTIONS = {"hydrostatic": 10, "dam_break": 16, "sloshing": 10,
                        # the robot-in-the-loop cases (bench/robot_cases.py): particles per depth,
                        # per cup radius (spun_cylinder)
                        "settled_load": 10, "spun_cylinder": 10, "swayed_tank": 10,
                        "faltinsen_surge": 15,
                        # the surface tension cases (bench/tension_cases.py): particles per cube side
                        "cube_to_sphere": 8, "laplace_droplet": 8}


def speed(arguments):
    cases = SPEED_CASES if arguments.scene is None else [(arguments.scene, arguments.scene, {})]
    if getattr(arguments, "terms", False):
        cases = TERM_CASES
    elif arguments.case:
        known = {label for label, _, _ in SPEED_CASES}
        unknown = [c for c in arguments.case if c not in known]
        if unknown:
            print(f"bench speed: unknown case {unknown[0]!r}; cases: {', '.join(sorted(known))}",
                  file=sys.stderr)
            return 2
        cases = [c for c in SPEED_CASES if c[0] in arguments.case]
    elif arguments.quick:
        cases = cases[:3]
    threads = arguments.threads or [None]
    problem = machine.thread_count_problem(threads)
    if problem:
        print(f"bench speed: --threads: {problem}", file=sys.stderr)
        return 2
    results = []
    host = machine.describe()
    if not arguments.json:
        print(f"machine: {machine.summary(host)}", flush=True)
    for (label, scene, overrides), count in ((case, count) for case in cases for count in threads):
        # side by side with SPlisHSPlasH: the same simulated seconds from the same start
        window = arguments.peer_seconds if arguments.peer and scene == "splash_dam_break" else None
        try:
            with machine.numba_threads(count):
                result = measure_speed(scene, overrides, min_seconds=arguments.seconds,
                                       profile=arguments.profile, sim_seconds=window)
        except SimulationUnstable as error:  # one case that blows up does not lose the others
            results.append({"case": label, "scene": scene, "error": str(error)})
            if not arguments.json:
                print(f"{label:>12}  unstable: {error}", flush=True)
            continue
        result["case"] = label
        result["threads"] = count or host["numba_threads"]
        results.append(result)
        if not arguments.json:
            iterations = ""
            if "density_iterations" in result:
                iterations = f"  iterations/step {result['density_iterations']:.1f} density"
                if "divergence_iterations" in result:
                    iterations += f" {result['divergence_iterations']:.1f} divergence"
            first = next(r for r in results if r.get("case") == label and "rtf" in r)
            scaling = (f"  {count} threads: {result['rtf'] / first['rtf']:.2f}x the first count"
                       if arguments.threads else "")
            print(f"{label:>12}  {result['particles']:>8d} particles  {result['solver']:<11}"
                  f"{result['particle_steps_per_s'] / 1e6:7.2f} M particle-steps/s  "
                  f"rtf {result['rtf']:6.3f}  density error {result['density_error_avg']:.4f} "
                  f"(compression {result['compression_avg']:.5f})"
                  f"{iterations}  compile {result['compile_s']:5.1f} s  (scene build "
                  f"{result['build_s']:.1f} s, {result['steps']} steps, peak memory "
                  f"{result['peak_memory_mb']:.0f} MB){scaling}", flush=True)
            if arguments.profile:
                print("              per step, ms: " + ", ".join(
                    f"{name} {ms:.2f}" for name, ms in result["profile_ms"].items()), flush=True)
    output = {"cases": results, "machine": host}
    if arguments.peer:
        from .speed import peer_splash

        output["peer"] = peer = peer_splash(arguments.peer_seconds)
        if not arguments.json:
            ours = [r for r in results if r["scene"] == "splash_dam_break" and "rtf" in r]
            print(f"{'SPlisHSPlasH':>12}  {peer['particles']:>8d} particles  DFSPH      "
                  f"{peer['particles'] * peer['steps'] / peer['wall_s'] / 1e6:7.2f} M particle-steps/s  "
                  f"rtf {peer['rtf']:6.3f}  ({peer['steps']} steps for {peer['sim_s']} s in "
                  f"{peer['wall_s']} s; {peer['peer']})"
                  + (f"  -> ours {ours[0]['rtf'] / peer['rtf']:.2f}x its real-time factor" if ours else ""),
                  flush=True)
    if arguments.json:
        print(json.dumps(output))
    return 0


def node(arguments):
    from .node import measure_node

    host = machine.describe()
    result = measure_node(arguments.scene, arguments.seconds, arguments.publish_rate,
                          roll_amplitude=arguments.roll_amplitude, period=arguments.period)
    result["machine"] = host
    if arguments.json:
        print(json.dumps(result))
    else:
        print(f"machine: {machine.summary(host)}")
        print(f"sim_node {result['scene']}: {result['particles']} particles, achieved real-time factor "
              f"{result['real_time_factor_achieved']:.3f}, {result['steps_per_second']:.1f} steps/s "
              f"(dt {result['dt_s'] * 1e3:.2f} ms), {result['clouds_per_second']:.1f} clouds/s received, "
              f"density error avg {result['density_error_avg']:.4f}, compression avg "
              f"{result['compression_avg']:.4f}"
              + (f", under a {result['roll_amplitude_deg']:g} degree roll of period "
                 f"{result['roll_period_s']:g} s" if result["roll_amplitude_deg"] else ", at rest"))
    return 0


def record(arguments):
    from .record import measure_recording

    return measure_recording(arguments)


def message(arguments):
    from .message import measure_messages

    for count, plain, rotated in measure_messages(arguments.count or DEFAULT_MESSAGE_COUNTS):
        print(f"PointCloud2 build, {count} particles: {plain * 1e3:.2f} ms "
              f"(rotated into world frame: {rotated * 1e3:.2f} ms)")
    return 0


def _overrides(pairs):
    from ..scene import parse_override

    return dict(parse_override(text) for text in pairs or [])


def _solvers(arguments):
    from .cases import SOLVERS

    return tuple(arguments.solver) if arguments.solver else SOLVERS


def accuracy(arguments):
    """Each validation case for each solver at a small resolution."""
    from .cases import run_case

    cases = arguments.case or list(ACCURACY_RESOLUTIONS)
    results = []
    for case in cases:
        for solver in _solvers(arguments):
            resolution = arguments.resolution or ACCURACY_RESOLUTIONS[case]
            r = run_case(case, solver, resolution, _overrides(arguments.set))
            results.append(r)
            if not arguments.json:
                print(f"{case:<12} {solver:<11} {r['particles']:>6} particles  {r['error_metric']} "
                      f"{r['error']:.4f}  compression {r['compression_avg']:.4f}  "
                      f"wall {r['wall_s']:.1f} s for {r['sim_s']:.3f} s (rtf {r['rtf']:.3f})",
                      flush=True)
    if arguments.json:
        print(json.dumps({"cases": [
            {"case": r["case"], "solver": r["solver"], "particles": r["particles"],
             "error": r["error"], "error_metric": r["error_metric"], "wall_s": r["wall_s"],
             "sim_s": r["sim_s"], "rtf": r["rtf"], "compile_s": r["compile_s"],
             "density_error_avg": r["density_error_avg"], "compression_avg": r["compression_avg"],
             "compression_max": r["compression_max"], "metrics": r["metrics"]} for r in results]}))
    return 0


def case_command(arguments):
    """One validation case (bench hydrostatic / dam-break / sloshing)."""
    from .cases import run_case

    results = []
    for solver in _solvers(arguments):
        for resolution in arguments.resolution or [None]:
            r = run_case(arguments.case_name, solver, resolution, _overrides(arguments.set))
            results.append(r)
            if not arguments.json:
                metrics = ", ".join(f"{k} {v:.4g}" for k, v in r["metrics"].items())
                print(f"{r['case']} {r['solver']} {r['particles']} particles ({r['dt_mode']}): "
                      f"{metrics}; compression avg {r['compression_avg']:.4f} max "
                      f"{r['compression_max']:.4f}; wall {r['wall_s']:.1f} s for {r['sim_s']:.3f} s "
                      f"(rtf {r['rtf']:.3f}, compile {r['compile_s']:.1f} s)", flush=True)
    if arguments.json:
        print(json.dumps({"cases": results}, default=str))
    return 0


def report(arguments):
    """The report's runs are a study (config/studies/report*.yaml, kept to the cases and solvers
    asked for), run by the sweep's machinery: locally, on a cluster or serially."""
    import time

    from .report import report_study, sweep_rows_to_results, write_report
    from .sweep import sweep

    started = time.perf_counter()
    try:
        study = report_study(quick=arguments.quick, solvers=_solvers(arguments),
                             cases=arguments.case)
    except ValueError as error:  # a StudyError of the shipped file, or no run asked for
        print(f"bench report: {error}", file=sys.stderr)
        return 2
    print(f"bench report: {len(study['runs'])} runs ({study['source']}) -> {arguments.out}",
          flush=True)
    done = sweep(study, out=arguments.out, scheduler=arguments.scheduler, workers=arguments.workers,
                 retry_failed=arguments.retry_failed)
    results, unstable = sweep_rows_to_results(done["rows"], study["runs"])
    elapsed = time.perf_counter() - started
    plots = write_report(results, arguments.out, elapsed, arguments.quick, unstable,
                         scheduler=done["scheduler"])
    print(f"wrote {arguments.out}/runs.csv, table.md, {', '.join(p + '.png' for p in plots)} "
          f"in {elapsed / 60:.1f} min", flush=True)
    return 0


def sweep_command(arguments):
    """A study file's runs on Dask (bench/sweep.py): results.csv, summary.md and plots."""
    from .sweep import StudyError, sweep

    try:
        sweep(arguments.study, out=arguments.out, scheduler=arguments.scheduler,
              workers=arguments.workers, retry_failed=arguments.retry_failed)
    except StudyError as error:
        print(f"bench sweep: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    return 0


def scheduler_options(sub):
    sub.add_argument("--scheduler", default="local",
                     help="local (default: a LocalCluster, one single-threaded worker per core, "
                          "NUMBA_NUM_THREADS=1 each), a scheduler address (tcp://host:8786), or "
                          "none (serially in this process)")
    sub.add_argument("--workers", type=int, help="LocalCluster workers (default: the cores)")
    sub.add_argument("--retry-failed", action="store_true",
                     help="run again the runs recorded as failed; the runs already in the results "
                          "folder's results.csv are skipped (resume)")


def main(argv=None):
    parser = argparse.ArgumentParser(prog="bench", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)
    speed_parser = commands.add_parser("speed", help="particle-steps per second of the whole step")
    speed_parser.add_argument("--json", action="store_true", help="print one JSON object {cases: [...]}")
    speed_parser.add_argument("--scene", help="only this scene (a preset name or YAML path)")
    speed_parser.add_argument("--seconds", type=float, default=3.0, help="wall seconds per case (default 3)")
    speed_parser.add_argument("--quick", action="store_true",
                              help="only the first three cases (the tank: live, accurate, pbf)")
    speed_parser.add_argument("--case", action="append", metavar="LABEL",
                              help="only this case of the list (repeatable), e.g. --case 1M")
    speed_parser.add_argument("--terms", action="store_true",
                              help="the 12k tank with wcsph/dfsph, one term on or off at a time")
    speed_parser.add_argument("--profile", action="store_true",
                              help="also time each pass (neighbour search, density, forces, pressure "
                                   "solve, boundary, integration, message build) per step")
    speed_parser.add_argument("--threads", action="append", type=int, metavar="N",
                              help="run each case at N Numba threads (repeatable: the same case at "
                                   "each count, with its speed against the first count's); N from "
                                   "1 to the cores Numba has (NUMBA_NUM_THREADS)")
    speed_parser.add_argument("--peer", action="store_true",
                              help="also time SPlisHSPlasH's DamBreakModel with ../shared/peers (after "
                                   "ours, in the same run; use with --scene splash_dam_break)")
    speed_parser.add_argument("--peer-seconds", type=float, default=1.0,
                              help="simulated seconds of the peer run, and of ours on "
                                   "splash_dam_break with --peer (default 1)")
    speed_parser.set_defaults(run=speed)

    def common(sub):
        from .cases import SOLVERS  # the validation runs' solvers: a new solver joins the choices

        sub.add_argument("--solver", action="append", choices=SOLVERS,
                         help="only this solver (repeatable; default all)")
        sub.add_argument("--set", action="append", metavar="KEY=VALUE",
                         help="scene override for every run, e.g. --set artificial_viscosity=0.05")

    accuracy_parser = commands.add_parser("accuracy", help="every validation case at a small resolution")
    accuracy_parser.add_argument("--json", action="store_true",
                                 help="print one JSON object {cases: [{case, solver, particles, error, "
                                      "error_metric, wall_s, sim_s, ...}]}")
    accuracy_parser.add_argument("--case", action="append", choices=tuple(ACCURACY_RESOLUTIONS))
    accuracy_parser.add_argument("--resolution", type=int, help="particles per depth / column side")
    common(accuracy_parser)
    accuracy_parser.set_defaults(run=accuracy)
    for name, case in (("hydrostatic", "hydrostatic"), ("dam-break", "dam_break"),
                       ("sloshing", "sloshing"), ("settled-load", "settled_load"),
                       ("spun-cylinder", "spun_cylinder"), ("swayed-tank", "swayed_tank"),
                       ("faltinsen-surge", "faltinsen_surge"), ("cube-to-sphere", "cube_to_sphere"),
                       ("laplace-droplet", "laplace_droplet")):
        sub = commands.add_parser(name, help=f"validation case {case}")
        sub.add_argument("--resolution", type=int, action="append",
                         help="particles per depth / column side / cup radius (repeatable)")
        sub.add_argument("--json", action="store_true")
        common(sub)
        sub.set_defaults(run=case_command, case_name=case)
    report_parser = commands.add_parser("report", help="speed against error: CSV, Markdown, plots")
    report_parser.add_argument("--quick", action="store_true", help="small resolutions (under 10 min)")
    report_parser.add_argument("--out", default="results", help="results folder (default results)")
    report_parser.add_argument("--case", action="append", choices=tuple(ACCURACY_RESOLUTIONS))
    scheduler_options(report_parser)
    common(report_parser)
    report_parser.set_defaults(run=report)
    sweep_parser = commands.add_parser("sweep", help="a study file's runs on Dask: a table, a "
                                                     "summary and plots")
    sweep_parser.add_argument("study", help="the study file (YAML; see bench/sweep.py)")
    scheduler_options(sweep_parser)
    sweep_parser.add_argument("--out", help="results folder (default: the study's out)")
    sweep_parser.set_defaults(run=sweep_command)
    node_parser = commands.add_parser("node", help="real-time factor of sim_node while it publishes")
    node_parser.add_argument("--scene", default="tank", help="preset name or YAML path (default tank)")
    node_parser.add_argument("--seconds", type=float, default=20.0, help="measuring window, s (default 20)")
    node_parser.add_argument("--publish-rate", type=float, default=30.0, help="Hz (default 30)")
    node_parser.add_argument("--roll-amplitude", type=float, default=0.0, metavar="DEG",
                             help="roll the container sinusoidally by this many degrees while "
                                  "measuring, as `tilt --roll-amplitude` (default 0: at rest)")
    node_parser.add_argument("--period", type=float, default=1.0, metavar="S",
                             help="period of that roll, s (default 1)")
    node_parser.add_argument("--json", action="store_true", help="print one JSON object")
    node_parser.set_defaults(run=node)
    record_parser = commands.add_parser(
        "record", help="sim_node's real-time factor with and without recording, the recorder "
                       "thread's CPU, bag size per simulated second and replay throughput")
    record_parser.add_argument("--scene", default="tank", help="preset name or YAML path (default tank)")
    record_parser.add_argument("--window", type=float, default=20.0,
                               help="wall seconds per phase (default 20)")
    record_parser.add_argument("--cycles", type=int, default=3,
                               help="recording on/off cycles (default 3)")
    record_parser.add_argument("--folder", default=None, help="where the bags go (default: a temp dir)")
    record_parser.add_argument("-p", action="append", default=[], metavar="NAME:=VALUE",
                               help="extra sim_node parameter (repeatable)")
    record_parser.set_defaults(run=record)
    message_parser = commands.add_parser("message", help="build time of one particles PointCloud2")
    message_parser.add_argument("--count", type=int, action="append",
                                help="particles (repeatable; default 10000 and 100000)")
    message_parser.set_defaults(run=message)
    from .stability import add_parser as add_stability_parser

    add_stability_parser(commands)
    arguments = parser.parse_args(argv)
    return arguments.run(arguments)


if __name__ == "__main__":
    sys.exit(main())
