"""Embedded export of a trained policy: ``python -m sles_jax.export RUN_DIR --agent I [--out DIR]``.

Thesis 5.1 wants the policy to shrink until it fits the robot's processor.
This writes, for the acting network (DDPG's actor, DQN's Q-network):

* ``policy_float32.npz`` -- the weights as float32;
* ``policy_int8.npz`` -- int8 weights with one float32 scale per output unit
  (symmetric, ``W ~ q * scale``, ``q`` in [-127, 127]) and float32 biases;
* ``sles_policy.h`` / ``sles_policy.c`` -- self-contained C99 with both weight
  sets and ``sles_policy_act`` (float32) / ``sles_policy_act_int8`` computing
  the environment action from an observation exactly as ``load_policy`` does:
  ReLU layers, then tanh (DDPG) or the argmax over the valid actions (DQN),
  then the learner-to-environment action map (``algorithms/actions.py``).

and prints each weight set's memory footprint.  A goal-conditioned agent's
goal input (its fixed task goal or HERGD's placeholder) is baked in.
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from algorithms.replay import hindsight
from sles_jax.engine import results
from sles_jax.engine.config import ConfigError, hparams
from sles_jax.robot.policy import load_policy


@dataclass
class Exported:
    """Everything the C code and the NumPy reference need."""

    kernels: list  # float32 [in, out] per layer
    biases: list  # float32 [out]
    tanh_output: bool  # DDPG actor; else a Q-network and an argmax
    obs_size: int
    goal_input: np.ndarray  # float32, appended to the observation (empty without goal inputs)
    valid: int  # Q-values taken into the argmax (the valid actions)
    mode: str  # "index" | "bins" | "scale" | "section": how the output becomes the env action
    low: float
    high: float
    count: int  # bins (DQN on a continuous env) or sections (DDPG on a discrete env)


def exported(run_dir, index: int) -> Exported:
    policy = load_policy(run_dir, index)
    static, config = policy.static, policy.config
    from sles_jax.engine.train import components

    env, actions, *_ = components(static)
    hp = jax.tree.map(jnp.asarray, hparams(config))
    env_params = env.params_from(static, hp)
    net = static.learner.acting_network(policy.params)
    layers = sorted(net["params"], key=lambda name: int(name.split("_")[1]))
    kernels = [np.asarray(net["params"][n]["kernel"], np.float32) for n in layers]
    biases = [np.asarray(net["params"][n]["bias"], np.float32) for n in layers]
    obs_size = env.obs_size(static)
    goal = np.zeros(0, np.float32)
    if static.goal_input:
        if policy.default_goal is None:
            raise ConfigError("this agent was trained on random goals; export bakes in a fixed goal")
        goal = np.asarray(hindsight.goal_input(jnp.asarray(policy.default_goal), hp, jnp.bool_(policy.discovered)),
                          np.float32)
    # the input map x -> s x + c folded into the first layer: (s x + c) W + b = x (s W) + (b + c 1 W)
    scale, shift = float(config.input_scale), float(config.input_shift)
    biases[0] = (biases[0] + shift * kernels[0].sum(axis=0)).astype(np.float32)
    kernels[0] = (scale * kernels[0]).astype(np.float32)
    valid = int(np.sum(np.asarray(actions.mask(env_params))))
    low, high = (float(v) for v in env.action_bounds(env_params)) if env.ACTION == "continuous" else (0.0, 0.0)
    if actions.discrete:
        mode, count = ("index", valid) if env.ACTION == "discrete" else ("bins", actions.size)
    else:
        mode, count = ("section", valid_env_actions(env, env_params)) if env.ACTION == "discrete" else ("scale", 0)
    return Exported(kernels, biases, not actions.discrete, obs_size, goal, valid, mode, low, high, count)


def valid_env_actions(env, env_params) -> int:
    return int(np.sum(np.asarray(env.action_mask(env_params))))


def quantize(kernel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Symmetric int8 per output unit: ``kernel ~ q * scale``."""
    scale = np.abs(kernel).max(axis=0) / 127.0
    scale = np.where(scale > 0, scale, 1.0).astype(np.float32)
    return np.clip(np.round(kernel / scale), -127, 127).astype(np.int8), scale


def numpy_act(e: Exported, obs: np.ndarray, int8: bool = False) -> np.ndarray:
    """The exported policy in NumPy float32 (the reference the C code is checked against)."""
    x = np.concatenate([np.asarray(obs, np.float32), np.broadcast_to(e.goal_input, obs.shape[:-1] + e.goal_input.shape)],
                       -1).astype(np.float32)
    for i, (w, b) in enumerate(zip(e.kernels, e.biases)):
        if int8:
            q, scale = quantize(w)
            x = (x @ q.astype(np.float32)) * scale + b
        else:
            x = x @ w + b
        if i < len(e.kernels) - 1:
            x = np.maximum(x, 0)
    if e.tanh_output:
        a = np.tanh(x)
        if e.mode == "scale":
            return e.low + (a + 1) * 0.5 * (e.high - e.low)
        return np.clip(np.floor((a[..., :1] + 1) * 0.5 * e.count), 0, e.count - 1)
    k = np.argmax(x[..., : e.valid], -1)[..., None].astype(np.float32)
    if e.mode == "bins":
        return e.low + k * (e.high - e.low) / (e.count - 1)
    return k


def footprint(e: Exported) -> tuple[int, int]:
    weights = sum(w.size for w in e.kernels)
    biases = sum(b.size for b in e.biases)
    scales = sum(w.shape[1] for w in e.kernels)
    return 4 * (weights + biases), weights + 4 * (biases + scales)


def cfloat(v: float) -> str:
    """A C float literal that round-trips float32."""
    return f"{v:.9e}f"


def _c_array(ctype: str, name: str, values: np.ndarray) -> str:
    fmt = cfloat if ctype == "float" else str
    body = ", ".join(fmt(v) for v in values.ravel().tolist())
    return f"static const {ctype} {name}[{values.size}] = {{{body}}};\n"


def c_sources(e: Exported) -> tuple[str, str]:
    """``(header, source)`` of the C99 policy."""
    n_in = e.obs_size + e.goal_input.size
    sizes = [n_in] + [w.shape[1] for w in e.kernels]
    act_size = 1 if (not e.tanh_output or e.mode == "section") else e.kernels[-1].shape[1]
    header = (
        "/* Generated by sles_jax.export: the greedy policy of one trained agent. */\n"
        "#ifndef SLES_POLICY_H\n#define SLES_POLICY_H\n\n"
        f"#define SLES_OBS_SIZE {e.obs_size}\n#define SLES_ACTION_SIZE {act_size}\n\n"
        "/* obs: SLES_OBS_SIZE floats as the environment senses them; action: SLES_ACTION_SIZE floats\n"
        "   (a bit index, or a torque in N*m). Float32 weights, and int8 weights with float scales. */\n"
        "void sles_policy_act(const float *obs, float *action);\n"
        "void sles_policy_act_int8(const float *obs, float *action);\n\n#endif\n")
    parts = ["/* Generated by sles_jax.export. C99, no dependencies beyond <math.h>. */\n",
             '#include <math.h>\n#include "sles_policy.h"\n\n', f"#define MAX_WIDTH {max(sizes)}\n",
             _c_array("float", "GOAL_INPUT", e.goal_input) if e.goal_input.size else ""]
    for i, (w, b) in enumerate(zip(e.kernels, e.biases)):
        q, scale = quantize(w)
        parts += [_c_array("float", f"W{i}", w.T.copy()), _c_array("float", f"B{i}", b),
                  _c_array("signed char", f"Q{i}", q.T.copy()), _c_array("float", f"S{i}", scale)]
    parts.append(
        "static void dense(const float *x, int n_in, int n_out, const float *w, const signed char *q,\n"
        "                  const float *s, const float *b, int relu, float *y) {\n"
        "    for (int j = 0; j < n_out; ++j) {\n"
        "        float acc = 0.0f;\n"
        "        if (w) { for (int i = 0; i < n_in; ++i) acc += x[i] * w[j * n_in + i]; }\n"
        "        else { for (int i = 0; i < n_in; ++i) acc += x[i] * (float)q[j * n_in + i]; acc *= s[j]; }\n"
        "        acc += b[j];\n"
        "        y[j] = (relu && acc < 0.0f) ? 0.0f : acc;\n"
        "    }\n}\n\n")
    parts.append("static void act(const float *obs, float *action, int int8) {\n"
                 "    float a[MAX_WIDTH], c[MAX_WIDTH];\n    float *x = a, *y = c, *t;\n")
    parts.append(f"    for (int i = 0; i < {e.obs_size}; ++i) x[i] = obs[i];\n")
    if e.goal_input.size:
        parts.append(f"    for (int i = 0; i < {e.goal_input.size}; ++i) x[{e.obs_size} + i] = GOAL_INPUT[i];\n")
    for i in range(len(e.kernels)):
        relu = int(i < len(e.kernels) - 1)
        parts.append(f"    dense(x, {sizes[i]}, {sizes[i + 1]}, int8 ? 0 : W{i}, Q{i}, S{i}, B{i}, {relu}, y); "
                     "t = x; x = y; y = t;\n")
    if e.tanh_output and e.mode == "scale":
        parts.append(f"    for (int j = 0; j < {sizes[-1]}; ++j)\n"
                     f"        action[j] = {cfloat(e.low)} + (tanhf(x[j]) + 1.0f) * 0.5f * "
                     f"({cfloat(e.high)} - {cfloat(e.low)});\n")
    elif e.tanh_output:
        parts.append(f"    float k = floorf((tanhf(x[0]) + 1.0f) * 0.5f * {e.count}.0f);\n"
                     f"    action[0] = k < 0.0f ? 0.0f : (k > {e.count - 1}.0f ? {e.count - 1}.0f : k);\n")
    else:
        parts.append(f"    int best = 0;\n    for (int j = 1; j < {e.valid}; ++j) if (x[j] > x[best]) best = j;\n")
        if e.mode == "bins":
            parts.append(f"    action[0] = {cfloat(e.low)} + (float)best * ({cfloat(e.high)} - {cfloat(e.low)}) / "
                         f"{e.count - 1}.0f;\n")
        else:
            parts.append("    action[0] = (float)best;\n")
    parts.append("}\n\nvoid sles_policy_act(const float *obs, float *action) { act(obs, action, 0); }\n"
                 "void sles_policy_act_int8(const float *obs, float *action) { act(obs, action, 1); }\n")
    return header, "".join(parts)


def export(run_dir, index: int, out: Path) -> list[Path]:
    e = exported(run_dir, index)
    out.mkdir(parents=True, exist_ok=True)
    results.write_npz(out / "policy_float32.npz",
                      {**{f"kernel_{i}": w for i, w in enumerate(e.kernels)},
                       **{f"bias_{i}": b for i, b in enumerate(e.biases)}})
    int8 = {}
    for i, w in enumerate(e.kernels):
        int8[f"kernel_{i}"], int8[f"scale_{i}"] = quantize(w)
        int8[f"bias_{i}"] = e.biases[i]
    results.write_npz(out / "policy_int8.npz", int8)
    header, source = c_sources(e)
    results.atomic_write(out / "sles_policy.h", header.encode())
    results.atomic_write(out / "sles_policy.c", source.encode())
    f32, i8 = footprint(e)
    print(f"float32 weights: {f32:,} bytes; int8 weights + scales: {i8:,} bytes ({f32 / i8:.1f}x smaller)")
    return [out / n for n in ("policy_float32.npz", "policy_int8.npz", "sles_policy.h", "sles_policy.c")]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m sles_jax.export", description=__doc__.split("\n")[0])
    p.add_argument("run_dir")
    p.add_argument("--agent", type=int, required=True)
    p.add_argument("--out", default=None, help="output directory (default RUN_DIR/export/agent_NNNNN)")
    args = p.parse_args(argv)
    out = Path(args.out) if args.out else Path(args.run_dir) / "export" / f"agent_{args.agent:05d}"
    try:
        for path in export(args.run_dir, args.agent, out):
            print(path)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
