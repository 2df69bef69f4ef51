"""The accelerator's off-policy program (``engine/off_policy.py`` ``make_chunks``, issue 44): after the warm-up,
which steps learn and each gradient step's phase in TD3's shared delay fixed at trace time, against the loop it
replaced -- a scan of single steps, each deciding whether it learns by a branch and TD3 reading its delay's phase
from its counter -- chunk by chunk and in a sweep (the runner switching executables)."""
import dataclasses

import jax
import numpy as np
import pytest

from sles_jax.engine import off_policy
from sles_jax.engine.config import Config, group_configs, stack_hparams
from sles_jax.engine.train import make_train


def graph(algorithm="td3", **kw):
    """Two agents' one graph: 3 episodes of 8 steps (``kw`` may change them), tiny networks."""
    env = {"env": "pendulum", "max_torque": 2.0} if algorithm in ("td3", "ddpg", "sac") else {"env": "bitflip", "n": 3}
    cfg = Config(algorithm=algorithm, steps_per_episode=8, batch_size=4, hidden=(8, 8),
                 **{"episodes": 3, "eval_every": 3, "chunk_episodes": 1, "warmup_steps": 4, **env, **kw})
    [(static, _, configs)] = group_configs([cfg.replace(seed=i) for i in range(2)])
    return static, configs


def test_cycles_are_what_the_warm_up_and_the_delay_allow():
    """After the warm-up a chunk starts g-aligned (g: gcd of the episode and the warm-up); its steps run
    train_every x delay at a time where that divides g, else train_every, else one with a branch."""
    static, _ = graph()
    assert (static.update_period, off_policy.alignment(static), off_policy.cycle(static)) == (2, 4, (2, 2))
    assert off_policy.cycle(graph(warmup_steps=3)[0]) == (1, 1)
    assert off_policy.cycle(graph(warmup_steps=0)[0]) == (2, 2)
    assert off_policy.cycle(graph(train_every=2)[0]) == (4, 2)
    assert off_policy.cycle(graph(train_every=2, policy_delay=4)[0]) == (2, 1)
    assert off_policy.cycle(graph(train_every=3)[0]) == (1, 1)
    assert off_policy.cycle(graph(policy_delay=3)[0]) == (1, 1)
    assert graph(updates_per_step=2)[0].update_period == 0
    assert group_configs([Config(algorithm="td3", policy_delay=d) for d in (2, 3)])[0][0].update_period == 0


def one_step_at_a_time(loop, agent, hp, ts, learning=True):
    """The loop before (whatever the chunk, ``learning``): every step a branch on whether it learns, TD3's phase
    from its counter."""
    del learning
    return jax.lax.scan(lambda a, t: off_policy.agent_step(loop, a, hp, t), agent, ts)


def trained(static, configs, monkeypatch, old=False, branch_free=True):
    """Every episode's metrics and the final learners of ``static``'s graph: with the old loop (``old``), or
    ``branch_free`` (an accelerator's program) or not (the CPU's)."""
    if old:
        monkeypatch.setattr(off_policy, "run_steps", one_step_at_a_time)
        static = dataclasses.replace(static, update_period=0)
    hp = stack_hparams(configs)
    train = make_train(static, branch_free=branch_free)
    carry = train.init(hp, jax.vmap(jax.random.PRNGKey)(np.asarray(hp.seed)))
    metrics = []
    for c in range(static.num_chunks):
        chunk = train.chunk if train.after_warmup is None or c < train.warmup_chunks else train.after_warmup
        carry, m = chunk(carry, hp)
        metrics.append(m)
    monkeypatch.undo()  # the old loop for this graph only
    return jax.tree.map(lambda *x: np.stack(x), *metrics), carry.agents.learner


CASES = {
    "td3, delay 2, two steps at a time": ("td3", {}),
    "td3, warm-up filling the first chunk": ("td3", {"warmup_steps": 8}),
    "td3, warm-up ending inside an episode": ("td3", {"warmup_steps": 6}),
    "td3, warm-up of 3 (then one step at a time, the delay from the counter)": ("td3", {"warmup_steps": 3}),
    "td3, two episodes a chunk": ("td3", {"episodes": 4, "chunk_episodes": 2, "eval_every": 2, "warmup_steps": 12}),
    "td3, train_every 2": ("td3", {"train_every": 2}),
    "td3, no warm-up": ("td3", {"warmup_steps": 0}),
    "ddqn, train_every 3 (a branch per step after the warm-up)": ("ddqn", {"train_every": 3}),
    "ddqn, prioritized, two gradient steps": ("ddqn", {"replay": "pprop", "updates_per_step": 2}),
}


DEFAULT_TIER = ("td3, warm-up ending inside an episode",)  # the others: -m full


@pytest.mark.slow
@pytest.mark.parametrize("case", [c if c in DEFAULT_TIER else pytest.param(c, marks=pytest.mark.full) for c in CASES])
def test_the_chunk_trains_as_one_step_at_a_time(case, monkeypatch):
    """Three episodes of two agents: the same losses, rewards, tests and learners (counters exactly) as the
    step-by-step loop, within float32 rounding (the update outside a branch may fuse differently)."""
    algorithm, kw = CASES[case]
    static, configs = graph(algorithm, **kw)
    new, new_learner = trained(static, configs, monkeypatch)
    old, old_learner = trained(static, configs, monkeypatch, old=True)
    if algorithm == "td3":
        np.testing.assert_array_equal(np.asarray(new_learner.updates), np.asarray(old_learner.updates))
    np.testing.assert_array_equal(np.isnan(new["loss"]), np.isnan(old["loss"]))
    for k in ("loss", "train_return", "eval_return"):
        np.testing.assert_allclose(new[k], old[k], rtol=1e-5, atol=1e-6, err_msg=k)
    for x, y in zip(jax.tree.leaves(new_learner), jax.tree.leaves(old_learner)):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-5, atol=1e-6)


@pytest.mark.slow
def test_a_sweep_switches_to_the_accelerators_program_after_the_warm_up(monkeypatch, tmp_path):
    """``SLES_BRANCH_FREE=1`` on the CPU: the runner compiles a second executable (two graphs fused, one of them
    DDQN's with its own warm-up) and calls it once every warm-up is over; the run's results match the CPU's
    program within float32 rounding."""
    from sles_jax import run_sweep
    from sles_jax.engine import fuse
    from sles_jax.engine.grid import Grid
    grid = Grid("t", "two learners", {"env": "bitflip", "n": 3, "steps_per_episode": 8, "batch_size": 4,
                                       "hidden": (8, 8), "episodes": 4, "eval_every": 2, "chunk_episodes": 1},
                {"variant": [{"algorithm": "ddqn", "warmup_steps": 6}, {"algorithm": "ddpg", "warmup_steps": 12}]},
                seeds=2)
    runs = {}
    for flag in ("0", "1"):
        monkeypatch.setenv("SLES_BRANCH_FREE", flag)
        traced = fuse.TRACE_COUNT["fused"]
        run = run_sweep(grid, out=tmp_path / flag, progress=False, checkpoint_every=None, fuse=True)
        assert fuse.TRACE_COUNT["fused"] - traced == 1 + int(flag), flag
        with np.load(run.run_dir / "curves.npz") as f:
            runs[flag] = {k: f[k] for k in ("loss", "train_return", "eval_return")}
    for k, x in runs["1"].items():
        np.testing.assert_allclose(x, runs["0"][k], rtol=1e-5, atol=1e-6, err_msg=k)


def test_a_bad_branch_free_setting_is_refused_in_one_line(monkeypatch):
    from sles_jax.engine.config import ConfigError
    from sles_jax.engine.train import branch_free_by_default
    monkeypatch.setenv("SLES_BRANCH_FREE", "yes")
    with pytest.raises(ConfigError, match="invalid SLES_BRANCH_FREE='yes': allowed 1"):
        branch_free_by_default()
