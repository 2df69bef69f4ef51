"""What a learner of the thesis's experiments would hold on the robot (issue 29 item 1; thesis ch. 5).

    python benchmarks/footprint.py [--set KEY=VALUE ...]

Per task, the thesis's learner with its defaults (``sles_jax/engine/footprint.py``: exact bytes from the
graph's state shapes, nothing trained): the acting network, every network with the optimizer, and the replay
memory as the run allocates it, at float32 / int8 / int4 weights.  ``--set`` changes every task's config
(e.g. ``capacity=10000`` or ``hidden=16,16``).
"""
from __future__ import annotations

import sys

import jax
import numpy as np

from sles_jax.engine import cli, footprint
from sles_jax.engine.config import Config, group_configs, parse_set, stack_hparams
from sles_jax.engine.train import make_train

TASKS = {  # what each task's learner is, as the thesis ran it (tables 3.1, 4.1)
    "bit-flip n = 8, DDQN (table 3.1)": {"env": "bitflip", "algorithm": "ddqn", "n": 8, "episodes": 50,
                                         "steps_per_episode": 200},
    "bit-flip n = 32, DDQN + HERGD": {"env": "bitflip", "algorithm": "ddqn", "n": 32, "episodes": 50,
                                      "steps_per_episode": 200, "hindsight": "hergd"},
    "pendulum, DDPG (table 3.1)": {"env": "pendulum", "algorithm": "ddpg", "episodes": 250, "steps_per_episode": 300},
    "real rover, DDPG (table 4.1)": {"env": "rover", "rover_agent": "real", "algorithm": "ddpg", "reward": "hybrid",
                                     "episodes": 1500,
                                     "steps_per_episode": 500},
}


def bytes_of(cfg: Config) -> dict:
    (static, _, configs), = group_configs([cfg])
    carry = jax.eval_shape(make_train(static).init, stack_hparams(configs), jax.ShapeDtypeStruct((1, 2), np.uint32))
    return footprint.of_graph(static, carry)


def kib(n: int) -> str:
    return f"{n / 1024:,.1f}"


def main(argv=None) -> int:
    p = cli.Parser(description=__doc__.split("\n\n")[0])
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="config for every task")

    def body() -> int:
        args = p.parse_args(argv)
        extra = dict(parse_set(item) for item in args.set)
        print("| task | acting f32 / int8 / int4 KiB | networks + optimizer f32 / int8 KiB | replay KiB (slots) | "
              "total f32 / int8 KiB |")
        print("|---|---|---|---|---|")
        for name, task in TASKS.items():
            cfg = Config(**{**task, **extra})
            b = bytes_of(cfg)
            (static, _, _), = group_configs([cfg])
            print(f"| {name} | {kib(b['bytes_acting_float32'])} / {kib(b['bytes_acting_int8'])} / "
                  f"{kib(b['bytes_acting_int4'])} | {kib(b['bytes_networks_float32'] + b['bytes_optimizer'])} / "
                  f"{kib(b['bytes_networks_int8'] + b['bytes_optimizer'])} | {kib(b['bytes_replay'])} "
                  f"({static.slots:,}) | {kib(b['bytes_total_float32'])} / {kib(b['bytes_total_int8'])} |")
        return 0

    return cli.run(body)


if __name__ == "__main__":
    sys.exit(main())
