"""sles-jax: the thesis 'A Self Learning Embedded System' (Bechtold 2019) as vmapped JAX graphs.

Three rooms: ``engine/`` (config, the training graph, runner, checkpoints,
run directories), ``thesis/`` (the thesis's experiments and analyses:
figures, protocols, the OU study) and ``robot/`` (the policy, the UDP server
and robot side, the embedded export).  ``python -m sles_jax.sweep``,
``serve``, ``robot_sim``, ``export`` and ``figures`` are the front doors.

Python API: ``run_sweep(grid, ...)`` runs a grid (``sles_jax.engine.grid.Grid``)
and returns what it wrote; ``run_search(grid, Space({...}), method="pbt")``
searches hyperparameters in one graph; ``load_policy(run_dir, index)`` gives
a saved agent's greedy policy as a NumPy callable.  Importing any module of
the project changes nothing of JAX; ``configure()`` (which the front doors
and ``run_sweep`` / ``run_search`` call) makes a CPU device per core and
registers the CPU's unrolled Threefry lowering (``sles_jax/engine/codegen.py``).
"""
import importlib

_EXPORTS = {"Config": "engine.config", "ConfigError": "engine.config", "Grid": "engine.grid",
            "load_policy": "robot.policy", "run_sweep": "sweep", "SweepResult": "sweep", "run_search": "search",
            "Space": "engine.space", "Choice": "engine.space", "Uniform": "engine.space", "LogUniform": "engine.space",
            "configure": "engine.codegen"}
__all__ = sorted(_EXPORTS)


def __getattr__(name):  # lazy, so `python -m sles_jax.sweep` does not import the module twice
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"sles_jax.{_EXPORTS[name]}"), name)
    raise AttributeError(name)
