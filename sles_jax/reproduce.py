"""``python -m sles_jax.reproduce``: see :mod:`sles_jax.thesis.reproduce`."""
import sys

from sles_jax.thesis.reproduce import main

if __name__ == "__main__":
    sys.exit(main())
