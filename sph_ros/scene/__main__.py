"""`python -m sph_ros.scene --markdown`: print the scene-key reference (docs/scene_keys.md)."""
import argparse

from .schema import markdown


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m sph_ros.scene", description=__doc__)
    parser.add_argument("--markdown", action="store_true", required=True,
                        help="print every scene key as a Markdown table")
    parser.parse_args(argv)
    print(markdown(), end="")


if __name__ == "__main__":
    main()
