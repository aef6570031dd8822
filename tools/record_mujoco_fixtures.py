#!/usr/bin/env python3
"""Record Gymnasium 1.4 MuJoCo episodes as JSON fixtures for the Rust replay tests.

    tools/setup_mujoco.sh --python        # pip install -r tools/requirements-mujoco.txt
    python3 tools/record_mujoco_fixtures.py [--out crates/bco-envs/tests/fixtures]

Writes `HalfCheetah-v5.json`, `Ant-v5.json`, `Hopper-v5.json` and `Walker2d-v5.json` in the
layout of the classic-control fixtures (tools/record_gymnasium_fixtures.py), replayed by
crates/bco-envs/tests/mujoco_fixtures.rs (`cargo test -p bco-envs --features mujoco`).

Each episode runs through `gym.make` (so the TimeLimit is Gymnasium's): `reset(seed=...)`,
then, for a perturbed start, `env.unwrapped.set_state(qpos, qvel)` (which is what Rust's
`Env::set_state` does: copy qpos/qvel, then `mj_forward`). The initial `{qpos, qvel}` is
recorded either way, since the Rust env draws its reset noise from its own generator.
Actions are float32 arrays from a seeded NumPy generator, wider than the action space and
with the exact bounds, zeros and -0.0 mixed in: Gymnasium writes them unclipped into
`data.ctrl` (MuJoCo clamps them to ctrlrange inside mj_step, as the actuators are
ctrllimited) and the control cost squares the unclipped float32 values.

Numbers: Gymnasium's MuJoCo observations are float64 and are written as `repr` of the
Python float (exact); Rust's observations are float32, so the test compares its float32
observations with these cast to float32, and also compares its float64 `state()` with
`[x_position] + obs[:nq - 1]` and `obs[nq - 1:nq - 1 + nv]` bit for bit (Ant: `[x, y] +
obs[:nq - 2]`; Hopper and Walker2d clip the observed qvel, so their per-step `qvels` are
recorded). Rewards are float64 `repr`s (exact);
actions are `repr(float(np.float32(x)))`, which parse back to the same float32.

Info: `info_keys` and `info_kinds` (each value's Python type: `float64`, `float32` or
`float`) of a step's info, the same on every step, and per step `infos`, the values in that
order (float32 ones as the Python float that holds them exactly); `reset_info` is
`_get_reset_info()` at the episode's start (after the perturbation, where there is one:
what a reset into that state reports), `reset_info_keys`/`reset_info_kinds` its layout.
"""

import argparse
import json
import os
import tempfile
import warnings

import gymnasium as gym
import mujoco
import numpy as np

warnings.filterwarnings("ignore")  # PassiveEnvChecker warnings


def f32(x):
    """A float32 value as the Python float that round-trips it."""
    return float(np.float32(x))


def f64s(a):
    return [float(x) for x in np.asarray(a, dtype=np.float64).ravel().tolist()]


SPECIALS = [-1.0, 1.0, 0.0, -0.0, -1.5, 1.5, np.nextafter(np.float32(1), np.float32(2))]


def random_actions(rng, dim, wide):
    """Uniform float32 actions on [-wide, wide]; each component is a special value
    one time in eight."""

    def act():
        a = rng.uniform(-wide, wide, dim)
        for i in range(dim):
            if rng.random() < 0.125:
                a[i] = SPECIALS[int(rng.integers(len(SPECIALS)))]
        return a.astype(np.float32)

    return act


# (name, reset seed, perturbation set after reset or None, action half-width, steps: None
#  for the whole episode up to termination or the time limit). A perturbation is
#  (qpos scale, qvel scale) or (qpos scale, qvel scale, {qvel index: added velocity}).
EPISODES = {
    "HalfCheetah-v5": [
        ("perturbed_random_to_time_limit", 0, (0.3, 1.0), 1.3, None),
        ("reset1_random", 1, None, 1.1, 150),
    ],
    "Ant-v5": [
        # qvel[2] is the torso's upward velocity: it flies above healthy_z_range's 1.0.
        ("kicked_up_until_unhealthy", 0, (0.05, 0.5, {2: 3.0}), 1.3, None),
        # Wide random actions make it hop above z = 1.0 within ~70 steps.
        ("reset1_random_until_unhealthy", 1, None, 1.1, None),
        ("reset2_gentle_to_time_limit", 2, None, 0.2, None),
    ],
    "Hopper-v5": [
        ("reset0_random_until_fall", 0, None, 1.2, None),
        # qvel scale 8: some observed velocities start clipped to [-10, 10].
        ("perturbed_fast_until_unhealthy", 1, (0.05, 8.0), 1.3, None),
        ("reset2_small_actions", 2, None, 0.3, 400),
    ],
    "Walker2d-v5": [
        ("reset0_random_until_fall", 0, None, 1.2, None),
        ("perturbed_fast_until_unhealthy", 1, (0.05, 8.0), 1.3, None),
        ("reset2_small_actions", 2, None, 0.3, 400),
    ],
}

# The qpos values the observation leaves out (recorded per step: `x_positions`, and
# `y_positions` for Ant) and whether the observation clips qvel (then `qvels` records the
# unclipped qvel per step).
SKIPPED_QPOS = {"HalfCheetah-v5": 1, "Ant-v5": 2, "Hopper-v5": 1, "Walker2d-v5": 1}
CLIPS_QVEL = {"Hopper-v5", "Walker2d-v5"}


def info_layout(info):
    """The keys of an info dict and each value's Python type."""
    kinds = {float: "float", np.float64: "float64", np.float32: "float32"}
    return list(info), [kinds[type(v)] for v in info.values()]


def record_episode(env_id, index, name, seed, perturb, wide, steps):
    env = gym.make(env_id)
    u = env.unwrapped
    reset_obs, first_info = env.reset(seed=seed)
    episode = {"name": name, "seed": seed, "source": "reset" if perturb is None else "set_state"}
    rng = np.random.default_rng(1000 * index + seed)
    if perturb is not None:
        qs, vs = perturb[:2]
        qpos = u.data.qpos + rng.uniform(-qs, qs, u.model.nq)
        qvel = u.data.qvel + vs * rng.standard_normal(u.model.nv)
        for i, v in (perturb[2] if len(perturb) > 2 else {}).items():
            qvel[i] += v
        u.set_state(qpos, qvel)
        obs = u._get_obs()
    else:
        obs = reset_obs
    reset_info = u._get_reset_info()
    if perturb is None:
        assert info_layout(reset_info) == info_layout(first_info)
        assert [float(v) for v in reset_info.values()] == [float(v) for v in first_info.values()]
    episode["reset_info_keys"], episode["reset_info_kinds"] = info_layout(reset_info)
    episode["reset_info"] = [float(v) for v in reset_info.values()]
    episode["qpos"] = f64s(u.data.qpos)
    episode["qvel"] = f64s(u.data.qvel)
    episode["obs"] = f64s(obs)

    act = random_actions(rng, env.action_space.shape[0], wide)
    actions, observations, rewards, x_positions, terminated, truncated = [], [], [], [], [], []
    y_positions, qvels, infos, layout = [], [], [], None
    while True:
        a = act()
        obs, r, te, tr, info = env.step(a)
        assert obs.dtype == np.float64 and isinstance(r, (float, np.floating)), (obs.dtype, type(r))
        layout = layout or info_layout(info)
        assert info_layout(info) == layout, (info_layout(info), layout)
        infos.append([float(v) for v in info.values()])
        actions.append([f32(x) for x in a.tolist()])
        observations.append(f64s(obs))
        rewards.append(float(r))
        x_positions.append(float(u.data.qpos[0]))
        y_positions.append(float(u.data.qpos[1]))
        qvels.append(f64s(u.data.qvel))
        terminated.append(bool(te))
        truncated.append(bool(tr))
        if te or tr or (steps is not None and len(actions) >= steps):
            break
    episode.update(
        actions=actions,
        observations=observations,
        rewards=rewards,
        x_positions=x_positions,
        terminated=terminated,
        truncated=truncated,
        final_qpos=f64s(u.data.qpos),
        final_qvel=f64s(u.data.qvel),
        info_keys=layout[0],
        info_kinds=layout[1],
        infos=infos,
    )
    if SKIPPED_QPOS[env_id] == 2:
        episode["y_positions"] = y_positions
    if env_id in CLIPS_QVEL:
        episode["qvels"] = qvels
    env.close()
    return episode


def space_json(space):
    """A Box: bounds as float32 bit patterns (JSON has no infinity); `dtype` is Gymnasium's."""
    bits = lambda a: [int(b) for b in np.asarray(a, dtype=np.float32).ravel().view(np.uint32)]
    return {
        "type": "Box",
        "dtype": str(space.dtype),
        "shape": list(space.shape),
        "low_bits": bits(space.low),
        "high_bits": bits(space.high),
    }


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    default_out = os.path.join(here, "..", "crates", "bco-envs", "tests", "fixtures")
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=default_out)
    args = parser.parse_args()
    out = os.path.abspath(args.out)
    os.makedirs(out, exist_ok=True)
    # MuJoCo appends its warnings (each load warns about `settotalmass`) to MUJOCO_LOG.TXT in
    # the working directory: keep that out of the checkout.
    os.chdir(tempfile.mkdtemp(prefix="mujoco-fixtures-"))

    for env_id, specs in EPISODES.items():
        episodes = [record_episode(env_id, i, *spec) for i, spec in enumerate(specs)]
        probe = gym.make(env_id)
        fixture = {
            "env_id": env_id,
            "gymnasium": gym.__version__,
            "mujoco": mujoco.__version__,
            "numpy": np.__version__,
            "max_episode_steps": gym.spec(env_id).max_episode_steps,
            "observation_space": space_json(probe.observation_space),
            "action_space": space_json(probe.action_space),
            "episodes": episodes,
        }
        path = os.path.join(out, f"{env_id}.json")
        with open(path, "w") as f:
            json.dump(fixture, f, separators=(",", ":"))
            f.write("\n")
        ends = [
            f"{e['name']}: {len(e['actions'])} steps"
            + (" terminated" if any(e["terminated"]) else "")
            + (" truncated" if e["truncated"][-1] else "")
            for e in episodes
        ]
        print(f"{env_id}: " + "; ".join(ends) + f" ({os.path.getsize(path)} bytes)")


if __name__ == "__main__":
    main()
