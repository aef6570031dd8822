#!/usr/bin/env python3
"""Record Gymnasium classic-control episodes as JSON fixtures for the Rust replay tests.

    pip install -r tools/requirements-fixtures.txt
    python3 tools/record_gymnasium_fixtures.py [--out crates/bco-envs/tests/fixtures]

For each of the five classic-control envs this writes `<EnvId>.json` with whole episodes run
through `gym.make` (so the TimeLimit is Gymnasium's): some start from `reset(seed=...)`, some
from a perturbed state set with `env.unwrapped.state = ...` right after the reset (the time
limit counts from that reset). Actions come from a seeded NumPy generator (continuous ones
include out-of-bound values and the exact bounds, to cover the clipping paths) or from simple
scripted policies that reach termination or survive to truncation.

Every episode's initial state is installed as `env.unwrapped.state = np.array(state,
dtype=np.float64)`, which is what `Env::set_state` does in Rust. (It changes nothing for the
trajectories: only Acrobot's reset state is float32 in Gymnasium, and Acrobot's step appends a
float64 torque before integrating. Its float32 reset observation is kept as `reset_obs`.)

Numbers: states and rewards are `repr` of the Python float (exact); float32 observations and
actions are written as `repr(float(np.float32(x)))`, which parses to the same double and so to
the same float32.

It also writes `numpy_float32_trig.json`: NumPy's float32 `np.cos`/`np.sin` (its own SIMD
algorithm, not libm's) on many inputs, as raw float32 bit patterns.
"""

import argparse
import json
import math
import os
import warnings

import gymnasium as gym
import numpy as np

warnings.filterwarnings("ignore")  # PassiveEnvChecker / stepping-after-terminated warnings


def f32(x):
    """A float32 value as the Python float that round-trips it."""
    return float(np.float32(x))


def state_list(state):
    return [float(x) for x in np.asarray(state, dtype=np.float64).tolist()]


def current_obs(env_id, unwrapped):
    """The observation Gymnasium computes for the current `unwrapped.state`."""
    if env_id == "Acrobot-v1":
        return unwrapped._get_ob()
    if env_id == "Pendulum-v1":
        return unwrapped._get_obs()
    return np.array(unwrapped.state, dtype=np.float32)


def random_discrete(n):
    def make(rng):
        return lambda env, obs: int(rng.integers(n))

    return make


def random_box(low, high, specials):
    """Uniform float32 actions on [low, high] (wider than the action space), with a special
    value (an exact bound, zero, ...) substituted one time in eight."""

    def make(rng):
        def act(env, obs):
            if rng.random() < 0.125:
                a = specials[int(rng.integers(len(specials)))]
            else:
                a = rng.uniform(low, high)
            return np.array([a], dtype=np.float32)

        return act

    return make


def scripted(fn):
    return lambda rng: (lambda env, obs: fn(env.unwrapped, obs))


def mcc_pump(u, obs):
    # Push along the velocity, at the bound (1.0, kept as the float32 action) or beyond it
    # (1.25, replaced by the Python float 1.0), depending on the position's third decimal.
    v = obs[1]
    mag = 1.25 if int(abs(obs[0]) * 1000) % 2 else 1.0
    return np.array([mag if v >= 0 else -mag], dtype=np.float32)


MCC_SPECIALS = [-1.0, 1.0, 0.0, -0.0, -1.5, 1.5, np.nextafter(np.float32(1), np.float32(2))]
PENDULUM_SPECIALS = [-2.0, 2.0, 0.0, -0.0, -3.0, 3.0]

# (name, seed, state set after reset or None, policy factory, extra steps after done)
EPISODES = {
    "MountainCar-v0": [
        ("reset0_random", 0, None, random_discrete(3), 0),
        ("reset1_pump_to_goal", 1, None, scripted(lambda u, o: 2 if o[1] >= 0 else 0), 0),
        ("left_wall", 2, [-1.15, -0.06], scripted(lambda u, o: 0), 0),
        ("near_goal", 3, [0.42, 0.03], scripted(lambda u, o: 2), 0),
        ("right_clip", 4, [0.59, 0.07], scripted(lambda u, o: 2), 0),
    ],
    "MountainCarContinuous-v0": [
        ("reset0_random", 0, None, random_box(-1.6, 1.6, MCC_SPECIALS), 0),
        ("reset1_pump_to_goal", 1, None, scripted(mcc_pump), 0),
        ("left_wall", 2, [-1.15, -0.065], random_box(-1.6, -0.5, [-1.0, -1.5]), 0),
        ("max_speed", 3, [-0.7, 0.0695], scripted(lambda u, o: np.array([1.0], np.float32)), 0),
        ("right_clip", 4, [0.59, 0.07], random_box(-1.6, 1.6, MCC_SPECIALS), 0),
        # Found by bisection: with no force the second step lands exactly on np.float32(0.45),
        # which reaches the goal only because NumPy compares it with 0.45 cast to float32.
        (
            "goal_exactly_float32_0.45",
            5,
            [0.41232030794026114, 0.02],
            scripted(lambda u, o: np.array([0.0], np.float32)),
            0,
        ),
    ],
    "CartPole-v1": [
        ("reset0_random", 0, None, random_discrete(2), 0),
        (
            "reset1_balance",
            1,
            None,
            scripted(
                lambda u, o: 1 if (o[2] + 0.5 * o[3] + 0.01 * o[0] + 0.1 * o[1]) > 0 else 0
            ),
            0,
        ),
        ("falling_then_steps_after_termination", 2, [0.0, 0.0, 0.2, 0.5], random_discrete(2), 5),
        ("cart_out", 3, [2.3, 1.5, 0.0, 0.0], random_discrete(2), 2),
        ("reset4_random", 4, None, random_discrete(2), 0),
    ],
    "Acrobot-v1": [
        ("reset0_random", 0, None, random_discrete(3), 0),
        ("reset1_swing_up", 1, None, scripted(lambda u, o: 2 if u.state[3] > 0 else 0), 0),
        ("fast_bounded", 2, [1.0, -2.0, 12.0, 27.0], random_discrete(3), 0),
        ("reset5_random", 5, None, random_discrete(3), 0),
        ("wrap_angles", 3, [3.1, -3.1, 5.0, -6.0], scripted(lambda u, o: 2 if u.state[3] > 0 else 0), 0),
    ],
    "Pendulum-v1": [
        ("reset0_random", 0, None, random_box(-3.0, 3.0, PENDULUM_SPECIALS), 0),
        ("reset1_random", 1, None, random_box(-2.5, 2.5, PENDULUM_SPECIALS), 0),
        ("fast_big_angle", 2, [50.0, 7.9], random_box(-3.0, 3.0, PENDULUM_SPECIALS), 0),
        ("negative_angle", 3, [-30.0, -8.0], random_box(-3.0, 3.0, PENDULUM_SPECIALS), 0),
    ],
}


def action_json(a):
    if isinstance(a, np.ndarray):
        return [f32(x) for x in a.tolist()]
    return int(a)


def record_episode(env_id, index, name, seed, state, policy_factory, extra):
    env = gym.make(env_id)
    u = env.unwrapped
    reset_obs, _ = env.reset(seed=seed)
    episode = {"name": name, "seed": seed, "source": "reset" if state is None else "set_state"}
    if state is None:
        episode["reset_obs"] = [f32(x) for x in reset_obs]
        episode["reset_state_dtype"] = str(np.asarray(u.state).dtype)
        state = state_list(u.state)
    # As Rust's set_state: a float64 array (see the module docstring).
    u.state = np.array(state, dtype=np.float64)
    obs = current_obs(env_id, u)
    episode["state"] = state_list(u.state)
    episode["obs"] = [f32(x) for x in obs]

    rng = np.random.default_rng(1000 * index + seed)
    policy = policy_factory(rng)
    actions, observations, rewards, terminated, truncated = [], [], [], [], []
    after_done = None
    while True:
        a = policy(env, obs)
        obs, r, te, tr, _ = env.step(a)
        actions.append(action_json(a))
        observations.append([f32(x) for x in obs])
        rewards.append(float(r))
        terminated.append(bool(te))
        truncated.append(bool(tr))
        if after_done is None and (te or tr):
            after_done = 0
        if after_done is not None:
            if after_done >= extra or tr:
                break
            after_done += 1
    if name == "goal_exactly_float32_0.45":
        assert len(actions) == 2 and terminated[-1] and obs[0] == np.float32(0.45), obs
    episode.update(
        actions=actions,
        observations=observations,
        rewards=rewards,
        terminated=terminated,
        truncated=truncated,
        final_state=state_list(u.state),
    )
    env.close()
    return episode


def space_json(space):
    """Discrete: `n`; Box: float32 bounds as bit patterns (JSON has no infinity)."""
    if isinstance(space, gym.spaces.Discrete):
        return {"type": "Discrete", "n": int(space.n)}
    bits = lambda a: [int(b) for b in np.asarray(a, dtype=np.float32).ravel().view(np.uint32)]
    return {
        "type": "Box",
        "dtype": str(space.dtype),
        "shape": list(space.shape),
        "low_bits": bits(space.low),
        "high_bits": bits(space.high),
    }


def trig_fixture():
    """NumPy's float32 cos/sin as bit patterns, over Acrobot's reset range and well beyond."""
    rng = np.random.default_rng(7)
    parts = [
        rng.uniform(-0.1, 0.1, 1500),
        rng.uniform(-4.0, 4.0, 1500),
        rng.uniform(-200.0, 200.0, 500),
        rng.uniform(-1e5, 1e5, 200),  # across the Cody-Waite limits (71476, 117436)
        rng.uniform(-1e7, 1e7, 50),
        # near odd multiples of pi/4, where the rounding of x * 2/pi to a quadrant decides
        (rng.integers(-200, 200, 1500) + 0.5 + rng.uniform(-3e-7, 3e-7, 1500)) * (math.pi / 2),
        [0.0, -0.0, 1e-30, -1e-30, 1e-42, 71476.0625, 71476.07, 117435.992, 117436.0, 3e38],
    ]
    x = np.concatenate([np.asarray(p, dtype=np.float64) for p in parts]).astype(np.float32)
    cos, sin = np.cos(x), np.sin(x)
    # The scalar path (what Gymnasium calls) gives the same as the array loop.
    for i in range(0, len(x), 7):
        assert np.cos(x[i]) == cos[i] or (np.isnan(cos[i]) and np.isnan(np.cos(x[i])))
        assert np.sin(x[i]) == sin[i] or (np.isnan(sin[i]) and np.isnan(np.sin(x[i])))
    bits = lambda a: [int(b) for b in a.view(np.uint32)]
    return {
        "numpy": np.__version__,
        "note": "np.cos/np.sin of float32 inputs, all values as float32 bit patterns",
        "x_bits": bits(x),
        "cos_bits": bits(cos),
        "sin_bits": bits(sin),
    }


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    default_out = os.path.join(here, "..", "crates", "bco-envs", "tests", "fixtures")
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=default_out)
    args = parser.parse_args()
    os.makedirs(args.out, exist_ok=True)

    for env_id, specs in EPISODES.items():
        episodes = [record_episode(env_id, i, *spec) for i, spec in enumerate(specs)]
        probe = gym.make(env_id)
        fixture = {
            "env_id": env_id,
            "gymnasium": gym.__version__,
            "numpy": np.__version__,
            "max_episode_steps": gym.spec(env_id).max_episode_steps,
            "observation_space": space_json(probe.observation_space),
            "action_space": space_json(probe.action_space),
            "episodes": episodes,
        }
        path = os.path.join(args.out, f"{env_id}.json")
        with open(path, "w") as f:
            json.dump(fixture, f, separators=(",", ":"))
            f.write("\n")
        ends = [
            f"{e['name']}: {len(e['actions'])} steps"
            + (" terminated" if any(e["terminated"]) else "")
            + (" truncated" if e["truncated"][-1] else "")
            for e in episodes
        ]
        print(f"{env_id}: " + "; ".join(ends))

    path = os.path.join(args.out, "numpy_float32_trig.json")
    with open(path, "w") as f:
        json.dump(trig_fixture(), f, separators=(",", ":"))
        f.write("\n")


if __name__ == "__main__":
    main()
