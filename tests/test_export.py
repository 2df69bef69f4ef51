"""Embedded export: float32 and int8 weights, and generated C99 that matches the JAX policy."""
import shutil
import subprocess

import numpy as np
import pytest

from sles_jax import load_policy
from sles_jax.robot.export import export, exported, footprint, numpy_act

HARNESS = r"""
#include <stdio.h>
#include "sles_policy.h"
int main(void) {
    float obs[SLES_OBS_SIZE], a[SLES_ACTION_SIZE], b[SLES_ACTION_SIZE];
    for (;;) {
        for (int i = 0; i < SLES_OBS_SIZE; ++i) if (scanf("%f", &obs[i]) != 1) return 0;
        sles_policy_act(obs, a);
        sles_policy_act_int8(obs, b);
        for (int j = 0; j < SLES_ACTION_SIZE; ++j) printf("%.9g %.9g ", a[j], b[j]);
        printf("\n");
    }
}
"""
AGENTS = ["ddpg_pendulum", "dqn_pendulum", "ddqn_bitflip", "ddpg_bitflip", "her_bitflip", "her_bitflip_bipolar"]


def states(policy, count=500, seed=0):
    rng = np.random.default_rng(seed)
    if policy.static.env == "bitflip":
        obs = (rng.random((count, policy.obs_size)) < 0.5).astype(np.float32)
        obs[:, policy.config.n:] = 0
        return obs
    theta, dot = rng.uniform(-np.pi, np.pi, count), rng.uniform(-8, 8, count)
    return np.stack([np.cos(theta), np.sin(theta), dot], 1).astype(np.float32)


@pytest.mark.parametrize("name", AGENTS)
def test_numpy_float_reference_equals_the_jax_policy(trained, name):
    run_dir, index = trained[name]
    policy = load_policy(run_dir, index)
    obs = states(policy)
    ours = numpy_act(exported(run_dir, index), obs)
    np.testing.assert_allclose(ours, np.asarray(policy(obs)).reshape(ours.shape), rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("name", AGENTS)
def test_int8_policy_stays_close_to_float(trained, name):
    """Stated tolerance: continuous actions within 2 % of the action range on every state; discrete
    actions equal on at least 95 % of states."""
    run_dir, index = trained[name]
    e = exported(run_dir, index)
    obs = states(load_policy(run_dir, index), 2000, seed=1)
    f, q = numpy_act(e, obs), numpy_act(e, obs, int8=True)
    if e.mode == "scale":
        assert np.abs(f - q).max() <= 0.02 * (e.high - e.low)
    else:
        assert np.mean(f == q) >= 0.95
    f32, i8 = footprint(e)
    assert i8 < f32 / 2  # (biases and scales stay float32; ~3.7x for the thesis 64/128 nets)


@pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler on this machine")
@pytest.mark.parametrize("name", AGENTS)
def test_generated_c_compiles_and_matches_jax(trained, name, tmp_path):
    run_dir, index = trained[name]
    policy = load_policy(run_dir, index)
    export(run_dir, index, tmp_path)
    (tmp_path / "main.c").write_text(HARNESS)
    exe = tmp_path / "policy"
    build = subprocess.run(["cc", "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-o", str(exe),
                            str(tmp_path / "main.c"), str(tmp_path / "sles_policy.c"), "-lm"],
                           capture_output=True, text=True)
    assert build.returncode == 0, build.stderr
    obs = states(policy, 300, seed=2)
    run = subprocess.run([str(exe)], input="\n".join(" ".join(f"{v:.9g}" for v in row) for row in obs),
                         capture_output=True, text=True, timeout=60)
    out = np.array([[float(v) for v in line.split()] for line in run.stdout.strip().splitlines()])
    c_float, c_int8 = out[:, 0::2], out[:, 1::2]
    jax_actions = np.asarray(policy(obs)).reshape(c_float.shape)
    # torques agree to float rounding; indices exactly, but for a rare argmax/section tie at rounding level
    close = np.isclose(c_float, jax_actions, atol=1e-4, rtol=0)
    assert close.mean() >= 0.99, np.c_[c_float, jax_actions][~close.all(1)][:5]
    np.testing.assert_allclose(c_int8, numpy_act(exported(run_dir, index), obs, int8=True), atol=1e-4)
