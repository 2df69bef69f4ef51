import os

# Tests run on the CPU (CI has no GPU); keep XLA from grabbing every core's threads for tiny graphs.
os.environ.setdefault("JAX_PLATFORMS", "cpu")
