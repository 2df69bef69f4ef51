"""The bit-flip protocol (thesis 3.4.2): the vmapped grid + stopping rule equals the sequential loop."""
import pytest

from sles_jax import Grid, run_sweep
from sles_jax.thesis.protocol import sequential_outcome
from sles_jax.engine.results import read_csv

TINY = {"env": "bitflip", "algorithm": "ddqn", "reward": "shaped", "batch_size": 16, "episodes": 4,
        "steps_per_episode": 12, "eval_every": 1, "hidden": (16, 16), "warmup_steps": 8, "n_max": 5}


def test_stopping_rule_by_hand():
    assert sequential_outcome({1: [True], 2: [False, True], 3: [False, False], 4: [True]}) == [1, 2, 3]
    assert sequential_outcome({1: [False], 2: [True]}) == [1]
    assert sequential_outcome({1: [True], 2: [True]}) == [1, 2]


@pytest.mark.full
@pytest.mark.slow
def test_vmapped_protocol_equals_sequential_protocol(tmp_path):
    grid = Grid(name="proto", description="", base=TINY, axes={"method": [{"replay": "expr"}]}, seeds=5,
                task="bitflip_protocol")
    vmapped = run_sweep(grid, out=tmp_path / "all", progress=False)
    [row] = read_csv(vmapped.run_dir / "protocol.csv")

    # the plain loop: n = 1, 2, ...; five fresh attempts each; stop after an n without a success
    attempts = successes = 0
    n, solved_max = 1, 0
    while n <= TINY["n_max"]:
        one_n = Grid(name=f"n{n}", description="", base={**TINY, "n": n}, seeds=5)
        res = run_sweep(one_n, out=tmp_path / f"n{n}", progress=False)
        wins = [r["solved_episode"] != "" for r in res.summary]
        attempts += len(wins)
        successes += sum(wins)
        if not any(wins):
            break
        solved_max = n
        n += 1
    assert int(row["attempts"]) == attempts
    assert float(row["success_rate"]) == successes / attempts
    assert int(row["max_n_solved"]) == solved_max
