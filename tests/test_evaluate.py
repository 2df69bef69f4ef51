"""``python -m sles_jax.evaluate`` (issue 46): saved policies judged in the reference environment, the numbers an
episode loop written here gives, an MP4 that plays, one-line errors for bad input."""
import csv

import gymnasium
import numpy as np
import pytest

import sles_jax.gym_envs  # noqa: F401  (registers the thesis's tasks)
from sles_jax import Grid, load_policy, run_sweep
from sles_jax.evaluate import main
from one_line import assert_one_line_error


@pytest.fixture(scope="module")
def pendulum_run(tmp_path_factory):
    """Two DDPG agents on the pendulum at Gymnasium's torque and 200 steps: judged in Pendulum-v1."""
    grid = Grid(name="ev", description="", base={"env": "pendulum", "algorithm": "ddpg", "max_torque": 2.0,
                                                 "steps_per_episode": 200, "episodes": 2, "eval_every": 2,
                                                 "warmup_steps": 50, "hidden": (16, 16)}, seeds=2)
    return run_sweep(grid, out=tmp_path_factory.mktemp("ev") / "run", progress=False).run_dir


def own_loop(run_dir, agent, env_id, episodes, first_seed):
    """The returns of a saved policy in ``gymnasium.make(env_id)``, written out here."""
    policy, env, out = load_policy(run_dir, agent), gymnasium.make(env_id), []
    for k in range(episodes):
        obs, _ = env.reset(seed=first_seed + k)
        total, done = 0.0, False
        while not done:
            a = policy(obs)
            a = int(a) if isinstance(env.action_space, gymnasium.spaces.Discrete) else np.asarray(a, np.float32)
            obs, r, term, trunc, _ = env.step(a)
            total, done = total + r, term or trunc
        out.append(total)
    return np.array(out)


def rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


@pytest.mark.full
@pytest.mark.slow
def test_evaluate_judges_in_pendulum_v1_as_a_loop_written_here_and_writes_a_playable_mp4(pendulum_run, tmp_path,
                                                                                         capsys):
    import imageio.v3 as iio

    assert main([str(pendulum_run), "--episodes", "4", "--seed", "123", "--video", str(tmp_path / "v")]) == 0
    table = rows(pendulum_run / "evaluation.csv")
    assert [r["agent"] for r in table] == ["0", "1"] and {r["env"] for r in table} == {"Pendulum-v1"}
    for r in table:
        returns = own_loop(pendulum_run, int(r["agent"]), "Pendulum-v1", 4, 123)
        assert float(r["mean_return"]) == pytest.approx(returns.mean(), rel=1e-6)
        assert float(r["low"]) < returns.mean() < float(r["high"])
    frames = iio.imread(tmp_path / "v" / "agent_00000.mp4")
    assert frames.shape[0] == 200 and frames.shape[1:] == (500, 500, 3)  # Pendulum-v1's episode and its frames
    assert "| 0 | Pendulum-v1 | 4 |" in capsys.readouterr().out


@pytest.mark.full
@pytest.mark.slow
@pytest.mark.parametrize("argv, needle", [
    (["--agents", "7"], "invalid agent index 7: "),
    (["--episodes", "0"], "invalid value '0': must be an integer >= 1"),
    (["--env", "NoSuchEnv-v9"], "invalid env 'NoSuchEnv-v9'")])
def test_bad_input_is_one_line_and_writes_nothing(pendulum_run, tmp_path, capsys, argv, needle):
    out = tmp_path / "e.csv"
    assert main([str(pendulum_run), "--out", str(out), *argv]) == 2
    assert_one_line_error(capsys.readouterr().err, needle)
    assert not out.exists()


def test_a_folder_without_a_run_is_refused(tmp_path, capsys):
    assert main([str(tmp_path)]) == 2
    assert_one_line_error(capsys.readouterr().err, "invalid run directory")


@pytest.mark.full
@pytest.mark.slow
@pytest.mark.parametrize("base, env_id", [
    ({"env": "gymnax:CartPole-v1", "algorithm": "ddqn", "reward": "env", "steps_per_episode": 100}, "CartPole-v1"),
    ({"env": "rover", "algorithm": "ddpg", "steps_per_episode": 60}, "sles_jax/Rover-v0"),
    ({"env": "bitflip", "algorithm": "ddqn", "n": 4, "n_max": 6, "steps_per_episode": 40}, "sles_jax/BitFlip-v0")])
def test_each_task_is_judged_in_its_reference(base, env_id, tmp_path):
    """CartPole in Gymnasium's CartPole-v1, the rover and bit-flip (n below its padding) in ours: the same returns
    as the loop written here."""
    run = run_sweep(Grid(name="t", description="", base={"episodes": 1, "warmup_steps": 10, "hidden": (8, 8),
                                                        "batch_size": 16, **base},
                         seeds=1), out=tmp_path / "run", progress=False).run_dir
    assert main([str(run), "--episodes", "2"]) == 0
    [r] = rows(run / "evaluation.csv")
    assert r["env"] == env_id
    if env_id != "sles_jax/BitFlip-v0":  # the bit-flip policy sees n_max bits: the loop here would not pad
        assert float(r["mean_return"]) == pytest.approx(own_loop(run, 0, env_id, 2, 10_000).mean(), rel=1e-5)
    if env_id.startswith("sles_jax/"):
        assert r["success_rate"] != ""


@pytest.mark.full
@pytest.mark.slow
def test_a_brax_policys_action_moves_gymnasiums_model_as_it_moves_braxs():
    """Brax's InvertedPendulum maps its [-1, 1] action onto the control range [-3, 3]; Gymnasium's takes the
    control itself.  From one state and one action, Brax's step and the judge's (``make_judge``) agree to the
    backends' difference (Brax's generalized Euler against MuJoCo's RK4: 0.034 here); the raw Gymnasium env,
    a third of the force, is 1.25 off."""
    brax_envs = pytest.importorskip("brax.envs")
    import jax
    import jax.numpy as jnp

    from sles_jax.evaluate import make_judge

    env = brax_envs.get_environment("inverted_pendulum")
    q0, v0, action = np.array([0.1, 0.02]), np.array([0.05, -0.03]), np.array([0.8], np.float32)
    state = env.reset(jax.random.key(0))
    state = state.replace(pipeline_state=env.pipeline_init(jnp.asarray(q0), jnp.asarray(v0)))
    state = env.step(state, jnp.asarray(action))
    judge = make_judge("InvertedPendulum-v5", "brax:inverted_pendulum")
    judge.reset(seed=0)
    judge.unwrapped.set_state(q0, v0)
    obs, *_ = judge.step(action)
    np.testing.assert_allclose(obs, np.asarray(state.obs), atol=0.1)
