"""The engine: configuration, the compiled training graph, the sweep runner, checkpoints and run directories.

Nothing here imports the thesis's analyses (``sles_jax.thesis``) or the robot
side (``sles_jax.robot``); they build on it.
"""
from sles_jax.engine import codegen

codegen.use_cpu_cores()  # before anything starts JAX's backend
codegen.unroll_threefry()
