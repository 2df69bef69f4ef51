"""``python -m sles_jax.export``: see :mod:`sles_jax.robot.export`."""
import sys

from sles_jax.robot.export import main

if __name__ == "__main__":
    sys.exit(main())
