"""Issue 26's tuning of DQN/DDQN on gymnax's CartPole-v1 (``env=gymnax:CartPole-v1``): 200 episodes of 500
steps (100 000 steps), epsilon 1 -> 0.05 over the first 20 000, gamma 0.99, batch 128, x replay capacity
(all of it / CleanRL's 10 000) x Adam rate x tau, seeds 0..4 (``benchmarks/learning_gymnax.py`` then trains the
chosen settings on seeds 100.. and judges them in Gymnasium's CartPole-v1).  Greedy tests of 10 episodes
after every 20th episode.  It takes no preset (``preset=none``): every setting it trains is its own.
"""
from sles_jax.engine.grid import Grid

GRID = Grid(
    name="gymnax_cartpole",
    description="issue 26: DDQN on gymnax CartPole-v1 x capacity 100k/10k x lr 1e-4/3e-4 x tau 0.005/0.002, "
                "100 000 steps",
    base={"env": "gymnax:CartPole-v1", "algorithm": "ddqn", "preset": "none", "steps_per_episode": 500, "episodes": 200,
          "chunk_episodes": 10, "eval_every": 20, "eval_episodes": 10, "gamma": 0.99, "eps_end": 0.05,
          "explore_steps": 20_000, "batch_size": 128},
    axes={"capacity": [100_000, 10_000], "lr": [1e-4, 3e-4], "tau": [0.005, 0.002]},
    seeds=5,
)
