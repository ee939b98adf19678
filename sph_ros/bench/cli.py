"""`bench`: speed and accuracy figures of the SPH core, printed (never asserted by timing tests)."""
import argparse
import json
import sys

from .speed import SPEED_CASES, measure_speed


def speed(arguments):
    cases = SPEED_CASES if arguments.scene is None else [(arguments.scene, arguments.scene, {})]
    if arguments.quick:
        cases = cases[:2]
    results = []
    for label, scene, overrides in cases:
        result = measure_speed(scene, overrides, min_seconds=arguments.seconds)
        result["case"] = label
        results.append(result)
        if not arguments.json:
            print(f"{label:>6}  {result['particles']:>8d} particles  {result['solver']:<11}"
                  f"{result['particle_steps_per_s'] / 1e6:7.2f} M particle-steps/s  "
                  f"rtf {result['rtf']:6.3f}  compile {result['compile_s']:5.1f} s  "
                  f"(scene build {result['build_s']:.1f} s, {result['steps']} steps)", flush=True)
    if arguments.json:
        print(json.dumps({"cases": results}))
    return 0


def node(arguments):
    from .node import measure_node

    result = measure_node(arguments.scene, arguments.seconds, arguments.publish_rate)
    if arguments.json:
        print(json.dumps(result))
    else:
        print(f"sim_node {result['scene']}: {result['particles']} particles, achieved real-time factor "
              f"{result['real_time_factor_achieved']:.3f}, {result['steps_per_second']:.1f} steps/s "
              f"(dt {result['dt_s'] * 1e3:.2f} ms), {result['clouds_per_second']:.1f} clouds/s received, "
              f"density error avg {result['density_error_avg']:.4f}")
    return 0


def main(argv=None):
    parser = argparse.ArgumentParser(prog="bench", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)
    speed_parser = commands.add_parser("speed", help="particle-steps per second of the whole step")
    speed_parser.add_argument("--json", action="store_true", help="print one JSON object {cases: [...]}")
    speed_parser.add_argument("--scene", help="only this scene (a preset name or YAML path)")
    speed_parser.add_argument("--seconds", type=float, default=3.0, help="wall seconds per case (default 3)")
    speed_parser.add_argument("--quick", action="store_true", help="only the first two cases")
    speed_parser.set_defaults(run=speed)
    node_parser = commands.add_parser("node", help="real-time factor of sim_node while it publishes")
    node_parser.add_argument("--scene", default="tank", help="preset name or YAML path (default tank)")
    node_parser.add_argument("--seconds", type=float, default=20.0, help="measuring window, s (default 20)")
    node_parser.add_argument("--publish-rate", type=float, default=30.0, help="Hz (default 30)")
    node_parser.add_argument("--json", action="store_true", help="print one JSON object")
    node_parser.set_defaults(run=node)
    arguments = parser.parse_args(argv)
    return arguments.run(arguments)


if __name__ == "__main__":
    sys.exit(main())
