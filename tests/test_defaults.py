"""Each learner's own defaults: TD3 and SAC take their papers', DQN/DDPG the thesis's table 3.1; an unset field
takes them, an explicit one wins, ``auto`` asks for them again; run directories record what ran, and old
ones read back with the behaviour they had."""
import json

import pytest

from sles_jax import sweep as front
from sles_jax.engine.config import Config, coerce, from_record, group_configs

# Typed from the papers and the thesis, not from the code: TD3 (Fujimoto et al. 2018, appendix C table 3 and
# sec. 6.1), SAC (Haarnoja et al. 2018b, appendix D table 1), the thesis's table 3.1 for DDPG and DQN/DDQN.
PAPERS = {
    "td3": {"actor_lr": 1e-3, "critic_lr": 1e-3, "tau": 0.005, "gamma": 0.99, "batch_size": 100,
            "hidden": (400, 300), "critic_action_layer": 0, "exploration": "gauss", "gauss_sigma": 0.1,
            "warmup_steps": 1000, "random_warmup": True, "policy_delay": 2, "target_noise": 0.2, "noise_clip": 0.5},
    "sac": {"actor_lr": 3e-4, "critic_lr": 3e-4, "alpha_lr": 3e-4, "tau": 0.005, "gamma": 0.99, "batch_size": 256,
            "hidden": (256, 256), "critic_action_layer": 0, "exploration": "none", "random_warmup": True,
            "entropy_scale": 1.0, "autotune": True},
    "ddpg": {"actor_lr": 1e-3, "critic_lr": 1e-3, "tau": 0.001, "gamma": 0.98, "hidden": (64, 128),
             "critic_action_layer": 1, "random_warmup": False, "ou_theta": 0.15, "ou_sigma": 0.2},
    "ddqn": {"lr": 1e-3, "tau": 0.001, "gamma": 0.98, "hidden": (64, 128), "exploration": "eg", "eps_start": 1.0,
             "eps_end": 0.1, "random_warmup": False},
}


@pytest.mark.parametrize("algorithm", PAPERS)
def test_each_learner_takes_its_own_defaults(algorithm):
    cfg = Config(env="pendulum", algorithm=algorithm)
    for key, value in PAPERS[algorithm].items():
        assert getattr(cfg, key) == value, (algorithm, key)


def test_an_explicit_value_wins_and_auto_asks_for_the_learners_again():
    assert Config(algorithm="td3", tau=0.02).tau == 0.02
    assert Config(algorithm="sac", tau=coerce("tau", "auto")).tau == 0.005
    assert Config(algorithm="ddpg", hidden=coerce("hidden", "auto")).hidden == (64, 128)
    # the graph's static config holds the learner's shape-fixing defaults
    (static, _, _), = group_configs([Config(env="pendulum", algorithm="td3")])
    assert static.hidden == (400, 300) and static.critic_action_layer == 0 and static.warmup_steps == 1000


def test_a_record_without_a_field_reads_back_with_the_fields_own_default():
    """A TD3 run directory written before the learners declared defaults: its record has the values it ran with
    (tau 0.001 then), and the fields added since take the behaviour it had (the action joining the critic's
    second layer, no uniform warm-up), not today's TD3 defaults."""
    old = {"env": "pendulum", "algorithm": "td3", "tau": 0.001, "hidden": [64, 128], "warmup_steps": 128,
           "exploration": "egc", "batch_size": 64, "gamma": 0.98}
    cfg = from_record(old)
    assert (cfg.tau, cfg.hidden, cfg.exploration, cfg.critic_action_layer, cfg.random_warmup) == \
        (0.001, (64, 128), "egc", 1, False)


def test_help_and_list_show_each_learners_defaults(capsys):
    with pytest.raises(SystemExit):
        front.main(["--help"])
    text = capsys.readouterr().out
    tau = next(line for line in text.splitlines() if line.strip().startswith("tau "))
    assert "0.001" in tau and "td3 0.005" in tau and "sac 0.005" in tau
    assert front.main(["--list"]) == 0
    listing = capsys.readouterr().out
    td3 = next(line for line in listing.splitlines() if line.strip().startswith("td3 "))
    assert "tau=0.005" in td3 and "hidden=400,300" in td3 and "exploration=gauss" in td3


@pytest.mark.full
@pytest.mark.slow
def test_config_json_records_the_values_each_agent_ran_with(tmp_path):
    out = tmp_path / "run"
    rc = front.main(["--grid", "pendulum_shaped", "--set", "algorithm=td3", "--set", "exploration=auto",
                     "--set", "replay=expr", "--set", "batch_size=auto", "--set", "episodes=1",
                     "--set", "steps_per_episode=120", "--set", "warmup_steps=8", "--set", "eval_every=1",
                     "--set", "eval_episodes=1", "--set", "hidden=8,8", "--seeds", "1", "--out", str(out),
                     "--no-progress"])
    assert rc == 0
    agent = json.loads((out / "config.json").read_text())["agents"][0]
    assert (agent["tau"], agent["gamma"], agent["exploration"], agent["batch_size"], agent["random_warmup"]) == \
        (0.005, 0.99, "gauss", 100, True)


def test_replacing_the_learner_takes_the_new_learners_defaults_but_keeps_explicit_values():
    """A config that changes its algorithm does not keep what the old learner's defaults filled in."""
    td3 = Config(env="pendulum").replace(algorithm="td3")
    assert (td3.tau, td3.batch_size, td3.hidden, td3.exploration, td3.critic_action_layer) == \
        (0.005, 100, (400, 300), "gauss", 0)
    back = Config(algorithm="td3").replace(algorithm="ddpg")
    assert (back.tau, back.hidden, back.exploration, back.critic_action_layer) == (0.001, (64, 128), "egc", 1)
    assert Config(algorithm="td3", tau=0.02).replace(algorithm="sac").tau == 0.02
    old = from_record({"env": "pendulum", "algorithm": "td3", "tau": 0.001})
    assert old.replace(seed=3).tau == 0.001  # a recorded value is explicit


def test_a_grid_that_sets_a_learners_default_field_says_so(capsys, tmp_path):
    from sles_jax.engine.grid import Grid, expand
    from sles_jax.engine.sweep import overridden_defaults

    grid = Grid(name="g", description="", base={"env": "pendulum", "algorithm": "td3", "tau": 0.001},
                axes={"batch_size": [16, 64]}, seeds=1)
    lines = overridden_defaults(expand(grid), {})
    assert lines == ["td3: the grid sets tau=0.001 (its own: 0.005), batch_size=16/64 (its own: 100); "
                     "--set KEY=auto takes the learner's own"]
    assert overridden_defaults(expand(grid, {"tau": 0.001}), {"tau": 0.001})[0].startswith("td3: the grid sets "
                                                                                            "batch_size")
