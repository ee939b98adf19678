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


def main(argv=None):
    parser = argparse.ArgumentParser(prog="bench", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)
    speed_parser = commands.add_parser("speed", help="particle-steps per second of the whole step")
    speed_parser.add_argument("--json", action="store_true", help="print one JSON object {cases: [...]}")
    speed_parser.add_argument("--scene", help="only this scene (a preset name or YAML path)")
    speed_parser.add_argument("--seconds", type=float, default=3.0, help="wall seconds per case (default 3)")
    speed_parser.add_argument("--quick", action="store_true", help="only the first two cases")
    speed_parser.set_defaults(run=speed)
    arguments = parser.parse_args(argv)
    return arguments.run(arguments)


if __name__ == "__main__":
    sys.exit(main())
