"""``python -m sles_jax.figures``: see :mod:`sles_jax.thesis.figures`."""
import sys

from sles_jax.thesis.figures import main

if __name__ == "__main__":
    sys.exit(main())
