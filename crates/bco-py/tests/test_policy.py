"""Policies from Python: the published experts through Policy.predict, against `bco eval`."""

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import bco
from conftest import ROOT, run_cli

EXPERTS = ROOT / "experts"


def test_a_discrete_expert_predicts_one_or_a_batch():
    policy = bco.Policy.load(EXPERTS / "cartpole-v1-ppo" / "policy.safetensors")
    assert policy.env_id == "CartPole-v1"
    env = gym.make("bco/CartPole-v1")
    obs, _ = env.reset(seed=0)
    action, state = policy.predict(obs, deterministic=True)
    assert state is None and action.shape == () and action.dtype == np.int64
    batch = np.stack([env.observation_space.sample() for _ in range(64)])
    actions, _ = policy.predict(batch, deterministic=True)
    assert actions.shape == (64,)
    one_by_one = [int(policy.predict(o, deterministic=True)[0]) for o in batch]
    assert actions.tolist() == one_by_one
    # Stochastic actions are draws from the softmax, repeatable from a seed.
    policy.seed(1)
    a = policy.predict(batch, deterministic=False)[0]
    policy.seed(1)
    b = policy.predict(batch, deterministic=False)[0]
    assert (a == b).all() and set(a.tolist()) <= {0, 1}


def test_the_policy_acts_as_bco_eval_measures_it():
    """A deterministic episode driven by Policy.predict returns what `bco eval` reports for
    the same policy (CartPole's expert balances to the time limit)."""
    path = EXPERTS / "cartpole-v1-ppo" / "policy.safetensors"
    policy = bco.Policy.load(path)
    env = gym.make("bco/CartPole-v1")
    obs, _ = env.reset(seed=0)
    total, done = 0.0, False
    while not done:
        obs, r, te, tr, _ = env.step(policy.predict(obs, deterministic=True)[0])
        total += r
        done = te or tr
    report = run_cli("eval", "--env", "CartPole-v1", "--policy", str(path), "--episodes", "5", "--seed", "0")
    assert total == 500.0 and "500" in report.stdout


def test_a_sac_expert_gives_box_actions_in_bounds():
    policy = bco.Policy.load(EXPERTS / "pendulum-v1-sac" / "policy.safetensors")
    env = gym.make("bco/Pendulum-v1")
    obs, _ = env.reset(seed=0)
    mean, _ = policy.predict(obs, deterministic=True)
    assert mean.shape == (1,) and mean.dtype == np.float32
    draws = np.stack([policy.predict(obs)[0] for _ in range(50)])
    assert draws.shape == (50, 1) and (np.abs(draws) <= 2.0).all()
    assert draws.std() > 0


def test_bad_observations_and_files_are_errors(tmp_path):
    policy = bco.Policy.load(EXPERTS / "cartpole-v1-ppo" / "policy.safetensors")
    with pytest.raises(ValueError, match="takes 4"):
        policy.predict(np.zeros(3))
    with pytest.raises(ValueError, match="shape"):
        policy.predict(np.zeros((2, 2, 4)))
    with pytest.raises(FileNotFoundError):
        bco.Policy.load(tmp_path / "nothing.safetensors")
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(b"not a network file")
    with pytest.raises(ValueError):
        bco.Policy.load(bad)
