"""onwing's mission executive: mission files, behaviour trees, the tick loop, the pack link."""

__version__ = "0.1.0"
