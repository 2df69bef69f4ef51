"""The engine: configuration, the compiled training graph, the sweep runner, checkpoints and run directories.

Nothing here imports the thesis's analyses (``sles_jax.thesis``) or the robot
side (``sles_jax.robot``); they build on it.  Importing it changes nothing of
JAX's configuration (``codegen.configure`` does, when a front door asks).
"""
