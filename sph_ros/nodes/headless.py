"""`sim_headless`: step a scene without ROS and print progress (no ROS needed)."""
import argparse
import sys
import time

from ..simulation import Simulation


def main(argv=None):
    parser = argparse.ArgumentParser(prog="sim_headless", description=__doc__)
    parser.add_argument("--scene", default="tank", help="preset name or YAML path (default tank)")
    parser.add_argument("--seconds", type=float, default=0.0, help="simulated seconds to run (0: until Ctrl-C)")
    arguments = parser.parse_args(argv)
    try:
        sim = Simulation.from_scene(arguments.scene)
    except ValueError as error:
        print(f"sim_headless: {error}", file=sys.stderr)
        return 2
    print(f"scene {sim.scene.name}: {sim.particle_count} particles, dt {sim.time_step} s", flush=True)
    started = time.perf_counter()
    last = started
    try:
        while arguments.seconds <= 0 or sim.time < arguments.seconds:
            sim.step()
            now = time.perf_counter()
            if now - last >= 1.0:
                d = sim.diagnostics
                print(f"t={d['time']:.3f} s  rtf {d['time'] / (now - started):.3f}  "
                      f"density error avg {d['density_error_avg']:.4f} max {d['density_error_max']:.4f}  "
                      f"outside {d['outside_count']}", flush=True)
                last = now
    except KeyboardInterrupt:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
