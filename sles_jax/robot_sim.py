"""``python -m sles_jax.robot_sim``: see :mod:`sles_jax.robot.robot_sim`."""
import sys

from sles_jax.robot.robot_sim import main

if __name__ == "__main__":
    sys.exit(main())
