"""The thesis's experiments and analyses: figures, the bit-flip protocol, the OU study, the rover figures.

Importing this package registers each grid task's hooks with the engine
(``sles_jax.engine.tasks``): a plain training grid draws its figures, the
bit-flip protocol adds its n axis and writes its table, the OU study records
noise instead of training.
"""
from sles_jax.engine.tasks import Task, register
from sles_jax.thesis import figures, ou_study, protocol


def _ou_run(configs, run_dir):
    rows = ou_study.run(configs, run_dir)
    figures.draw(run_dir)
    return rows


register(Task("train", report=lambda run_dir, configs, rows, meta: figures.draw(run_dir)))
register(Task("bitflip_protocol", prepare=protocol.with_n_axis, report=protocol.report))
register(Task("ou_study", run=_ou_run))
