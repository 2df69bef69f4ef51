"""``python -m sles_jax.serve``: see :mod:`sles_jax.robot.serve`."""
import sys

from sles_jax.robot.serve import main

if __name__ == "__main__":
    sys.exit(main())
