"""``python -m hw_sim ...``: the same as ``onwing sim ...``."""

from __future__ import annotations

import argparse
import sys

from hw_sim.launch import add_arguments, main

if __name__ == "__main__":
    parser = argparse.ArgumentParser(prog="python -m hw_sim", description="run the simulated actuation pack as a Zenoh node")
    add_arguments(parser)
    sys.exit(main(parser.parse_args()))
