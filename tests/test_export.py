"""Embedded export: float32 and int8 weights, and generated C99 that matches the JAX policy."""
import functools
import shutil
import subprocess

import numpy as np
import pytest

from sles_jax import load_policy
from sles_jax.robot import export as export_lib
from sles_jax.robot.export import export, numpy_act, random_observations
from one_line import assert_one_line_error

exported = functools.lru_cache(maxsize=None)(export_lib.exported)  # calibration once per agent and session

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
AGENTS = [pytest.param(name, marks=pytest.mark.full) for name in ("ddpg_pendulum", "dqn_pendulum", "ppo_pendulum")] + [
    "ddqn_bitflip", "ddpg_bitflip", "her_bitflip", "her_bitflip_bipolar"]  # the pendulum's agents: the full tier


def states(run_dir, index, count=500, seed=0):
    return random_observations(exported(run_dir, index), count, seed)


@pytest.mark.parametrize("name", AGENTS)
def test_numpy_float_reference_equals_the_jax_policy(trained, name):
    run_dir, index = trained[name]
    policy = load_policy(run_dir, index)
    obs = states(run_dir, index)
    ours = numpy_act(exported(run_dir, index), obs)
    np.testing.assert_allclose(ours, np.asarray(policy(obs)).reshape(ours.shape), rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("name", AGENTS)
def test_int8_policy_stays_close_to_float(trained, name):
    """Stated tolerance: continuous actions within 2 % of the action range on every state; discrete
    actions equal on at least 95 % of states."""
    run_dir, index = trained[name]
    e = exported(run_dir, index)
    obs = states(run_dir, index, 2000, seed=2)
    f, q = numpy_act(e, obs), numpy_act(e, obs, int8=True)
    if e.mode == "scale":
        assert np.abs(f - q).max() <= 0.02 * (e.high - e.low)
    else:
        assert np.mean(f == q) >= 0.98
    sizes = [w.shape for w in e.kernels]
    assert export_lib.weight_bytes(e, "float32") == sum(4 * (i * o + o) for i, o in sizes)
    assert export_lib.weight_bytes(e, "int8") == sum(i * o + 4 * 2 * o for i, o in sizes)  # q, scale + bias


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
    obs = states(run_dir, index, 300, seed=3)
    run = subprocess.run([str(exe)], input="\n".join(" ".join(f"{v:.9g}" for v in row) for row in obs),
                         capture_output=True, text=True, timeout=60)
    out = np.array([[float(v) for v in line.split()] for line in run.stdout.strip().splitlines()])
    c_float, c_int8 = out[:, 0::2], out[:, 1::2]
    jax_actions = np.asarray(policy(obs)).reshape(c_float.shape)
    # torques agree to float rounding; indices exactly, but for a rare argmax/section tie at rounding level
    close = np.isclose(c_float, jax_actions, atol=1e-4, rtol=0)
    assert close.mean() >= 0.99, np.c_[c_float, jax_actions][~close.all(1)][:5]
    np.testing.assert_allclose(c_int8, numpy_act(exported(run_dir, index), obs, int8=True), atol=1e-4)


INT8_HARNESS = r"""
#include <stdio.h>
#include "sles_policy.h"
int main(void) {
    float obs[SLES_OBS_SIZE] = {0}, a[SLES_ACTION_SIZE];
    ENTRY(obs, a);
    printf("%g\n", a[0]);
    return 0;
}
"""


def rodata_bytes(binary) -> int:
    """Read-only data of a linked program, from binutils' own listing (``size -A``)."""
    listing = subprocess.run(["size", "-A", str(binary)], capture_output=True, text=True, check=True).stdout
    return sum(int(line.split()[1]) for line in listing.splitlines() if line.startswith(".rodata"))


@pytest.mark.skipif(shutil.which("cc") is None or shutil.which("size") is None, reason="no C toolchain")
def test_one_precision_links_only_its_own_weights(trained, tmp_path, capsys):
    """A program that calls only the int8 entry point carries the int8 weights (1 byte each + float scales and
    biases), not the float ones; its float twin carries 4 bytes a weight.  Hand-computed from the layer shapes."""
    run_dir, index = trained["ddqn_bitflip"]
    shapes = [w.shape for w in exported(run_dir, index).kernels]
    int8_bytes = sum(i * o + 8 * o for i, o in shapes)
    float_bytes = sum(4 * (i * o + o) for i, o in shapes)
    for precision, entry, weights, other in (("int8", "sles_policy_act_int8", int8_bytes, float_bytes),
                                             ("float32", "sles_policy_act", float_bytes, int8_bytes)):
        out = tmp_path / precision
        files = export(run_dir, index, out, precision)
        assert sorted(p.name for p in files) == sorted([f"policy_{precision}.npz", "sles_policy.h", "sles_policy.c"])
        printed = capsys.readouterr().out
        assert f"{precision}: weights {weights:,} B; compiled (cc -Os, this machine): code " in printed
        assert ("int8" if precision == "float32" else "float32:") not in printed
        header = (out / "sles_policy.h").read_text()
        assert entry + "(" in header and header.count("void sles_policy_act") == 1
        (out / "main.c").write_text(INT8_HARNESS.replace("ENTRY", entry))
        exe = out / "policy"
        build = subprocess.run(["cc", "-std=c99", "-Os", "-Wall", "-Wextra", "-Werror", "-o", str(exe),
                                str(out / "main.c"), str(out / "sles_policy.c"), "-lm"], capture_output=True, text=True)
        assert build.returncode == 0, build.stderr
        assert weights <= rodata_bytes(exe) < weights + min(other, 1024)  # its weights and a few constants only


def test_export_bad_input_is_one_line_and_writes_nothing(trained, tmp_path, capsys):
    import json

    run_dir, index = trained["ddqn_bitflip"]
    broken = tmp_path / "broken"
    shutil.copytree(run_dir, broken)
    config = (broken / "config.json").read_text()

    def refused(argv, needle):
        assert export_lib.main(argv) == 2
        err = capsys.readouterr().err
        assert_one_line_error(err, needle)

    (broken / "config.json").write_text(config[: len(config) // 2])
    refused([str(broken), "--agent", "0"], "config.json is not valid JSON")
    (broken / "config.json").write_text(json.dumps({}))
    refused([str(broken), "--agent", "0"], "config.json is without its list of agents")
    (broken / "config.json").write_bytes(b"\x89PNG\r\n\x1a\n\xff\xfe")
    refused([str(broken), "--agent", "0"], "config.json is not valid JSON")
    (broken / "config.json").write_text(config)
    params = broken / "params" / "agent_00000.npz"
    params.write_bytes(params.read_bytes()[:100])
    refused([str(broken), "--agent", "0"], "agent_00000.npz is damaged (BadZipFile")
    params.unlink()
    refused([str(broken), "--agent", "0"], "agent_00000.npz is missing: restore the file or run the grid again")
    assert not (broken / "export").exists()
    for unwritable in ("/proc/sles_export", str(tmp_path / "a_file" / "x")):  # read-only even for root; a file
        (tmp_path / "a_file").write_text("not a directory")
        refused([str(run_dir), "--agent", str(index), "--out", unwritable],
                f"cannot write the export to '{unwritable}'")
    refused([str(run_dir), "--agent", str(index), "--out", ""], "argument --out: invalid value '': must be a "
            "directory path")
    refused([str(run_dir), "--agent", str(index), "--precision", "int4"], "argument --precision: invalid choice")
    refused([str(run_dir), "--agent", "-1"], "argument --agent: invalid value '-1': must be an agent index >= 0")
