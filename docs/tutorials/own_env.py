"""Tutorial: BCO* on your own Gymnasium env (docs/tutorials/own-env.md includes its sections).

Run from a folder holding line_world.py; CI runs it (crates/bco-py/tests/test_tutorials.py).
"""

import json

# --8<-- [start:demos]
import gymnasium as gym
import numpy as np

import bco
import line_world  # registers "LineWorld-v0" with Gymnasium


def expert_action(obs):
    """The demonstrator: step towards 0, stay when close."""
    return 0 if obs[0] > 0.05 else (2 if obs[0] < -0.05 else 1)


env = gym.make("LineWorld-v0")
episodes = []
for seed in range(20):
    obs, _ = env.reset(seed=seed)
    observations, actions, rewards = [obs], [], []
    done = False
    while not done:
        action = expert_action(obs)
        obs, reward, terminated, truncated, _ = env.step(action)
        observations.append(obs)
        actions.append(action)
        rewards.append(reward)
        done = terminated or truncated
    episode = {"observations": np.array(observations), "rewards": np.array(rewards)}
    if seed == 0:
        episode["actions"] = np.array(actions)  # the one labeled demonstration (D0)
    episodes.append(episode)

demos = bco.Demonstrations.from_episodes("LineWorld-v0", episodes)
print(demos)
# --8<-- [end:demos]
assert len(demos) == 20 and demos[0].actions is not None and demos[1].actions is None

# --8<-- [start:train]
run = bco.train(
    "bco-star",
    env="LineWorld-v0",
    demos=demos,
    labeled=1,  # K: the demonstrations whose actions BCO* sees
    seed=0,
    out="runs/line-world",
    expert="demos",  # normalized reward 1 = the demonstrations' mean return
    eval_episodes=50,
    # D0 moves the point one way only: exploration lets the rollouts show the other actions.
    config={"bco_star": {"max_iterations": 3, "exploration_epsilon": 0.3}},
)
for row in run.progress:
    print(row["iteration"], row["env_steps"], round(row["normalized_reward"], 3))
# --8<-- [end:train]
assert [row["iteration"] for row in run.progress] == [0, 1, 2, 3], run.progress
assert run.normalized_reward > 0.8, run.progress

# --8<-- [start:policy]
policy = run.policy  # also: bco.Policy.load("runs/line-world/policy.safetensors")
obs, _ = env.reset(seed=123)
total = 0.0
for _ in range(30):
    action, _ = policy.predict(obs, deterministic=True)  # Stable-Baselines3's signature
    obs, reward, terminated, truncated, _ = env.step(action)
    total += reward
print("return from seed 123:", round(total, 3))
# --8<-- [end:policy]

# --8<-- [start:evaluate]
baseline = bco.evaluate("LineWorld-v0", "random", episodes=100, seed=0)
print(f"random policy: {baseline['mean']:.3f} +- {baseline['std']:.3f} over {baseline['episodes']}")
# --8<-- [end:evaluate]
assert baseline["episodes"] == 100 and baseline["mean"] < 0

# --8<-- [start:kwargs]
run_slow = bco.train(
    "bco-star",
    env=lambda: gym.make("LineWorld-v0", step_size=0.05),
    demos=demos,
    labeled=1,
    seed=0,
    out="runs/line-world-slow",
    expert="demos",
    eval_episodes=50,
    config={"bco_star": {"max_iterations": 1}},
)
print(run_slow.config["env_kwargs"])
# --8<-- [end:kwargs]
assert json.loads(run_slow.config["env_kwargs"]) == {"step_size": 0.05}, run_slow.config

# --8<-- [start:save]
demos.save("demos/line-world")  # a Minari dataset folder, which the CLI reads
# --8<-- [end:save]
