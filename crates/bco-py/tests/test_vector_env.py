"""Gymnasium's info and autoreset modes: bco's MuJoCo envs give Gymnasium v5's info (keys,
Python types, values), and bco's vector env in each autoreset mode gives what Gymnasium's own
``SyncVectorEnv`` gives over bco's single env with the same mode and seeds, infos included."""

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv

import bco

MUJOCO_ALL = ["HalfCheetah-v5", "Hopper-v5", "Walker2d-v5", "Ant-v5"]


def _same_value(a, b):
    """Equal as Gymnasium's: the same Python type and the same value, bit for bit."""
    if type(a) is not type(b):
        return False
    return a == b or (math.isnan(a) and math.isnan(b))


def _assert_same_info(ours, theirs, where):
    assert list(ours) == list(theirs), f"{where}: keys {list(ours)} != {list(theirs)}"
    for k in theirs:
        assert _same_value(ours[k], theirs[k]), (
            f"{where}: info[{k!r}] = {ours[k]!r} ({type(ours[k]).__name__}), "
            f"Gymnasium's {theirs[k]!r} ({type(theirs[k]).__name__})"
        )


@pytest.mark.parametrize("env_id", MUJOCO_ALL)
def test_mujoco_info_equals_gymnasiums(env_id):
    """From the same state and actions, each step's info has Gymnasium's keys in order, each
    value of Gymnasium's type, equal to the bit; a reset's info is Gymnasium's
    ``_get_reset_info()`` of the same state."""
    ours, theirs = gym.make(f"bco/{env_id}"), gym.make(env_id)
    theirs.action_space.seed(3)
    steps = 0
    for episode in range(2):
        _, reset_info = ours.reset(seed=episode)
        theirs.reset(seed=episode)
        theirs.unwrapped.set_state(ours.unwrapped.qpos, ours.unwrapped.qvel)
        _assert_same_info(reset_info, theirs.unwrapped._get_reset_info(), f"{env_id} reset")
        for t in range(150):
            action = theirs.action_space.sample() * np.float32(1.3)
            *_, te1, tr1, info1 = ours.step(action)
            *_, te2, tr2, info2 = theirs.step(action)
            _assert_same_info(info1, info2, f"{env_id} episode {episode} step {t}")
            assert (te1, tr1) == (te2, tr2)
            steps += 1
            if te1 or tr1:
                break
    assert steps >= 40


def test_classic_info_is_empty_as_gymnasiums():
    env = gym.make("bco/CartPole-v1")
    assert env.reset(seed=0)[1] == {}
    assert env.step(0)[4] == {}


def _same_array(ours, theirs, where):
    assert isinstance(ours, np.ndarray) and ours.dtype == theirs.dtype, (
        f"{where}: {getattr(ours, 'dtype', type(ours))} != {theirs.dtype}"
    )
    assert ours.shape == theirs.shape, where
    if theirs.dtype == object:
        for i, (a, b) in enumerate(zip(ours, theirs)):
            if b is None:
                assert a is None, f"{where}[{i}]"
            else:
                np.testing.assert_array_equal(a, b, err_msg=f"{where}[{i}]")
                assert a.dtype == b.dtype, f"{where}[{i}]"
    else:
        np.testing.assert_array_equal(ours, theirs, err_msg=where)


def _assert_same_infos(ours, theirs, where):
    assert set(ours) == set(theirs), f"{where}: keys {sorted(ours)} != {sorted(theirs)}"
    for k in theirs:
        if isinstance(theirs[k], dict):
            _assert_same_infos(ours[k], theirs[k], f"{where}[{k!r}]")
        else:
            _same_array(ours[k], theirs[k], f"{where}[{k!r}]")


# (env, time limit: short, so that episodes end by truncation too, steps)
CASES = [("CartPole-v1", 40, 200), ("Hopper-v5", 60, 200)]


@pytest.mark.parametrize("mode", list(AutoresetMode))
@pytest.mark.parametrize("env_id,limit,steps", CASES)
def test_vector_env_equals_sync_vector_env_in_each_autoreset_mode(env_id, limit, steps, mode):
    n = 3
    ours = bco.make_vec(f"bco/{env_id}", num_envs=n, num_threads=2, max_episode_steps=limit,
                        autoreset_mode=mode)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        theirs = SyncVectorEnv(
            [lambda: gym.make(f"bco/{env_id}", max_episode_steps=limit) for _ in range(n)],
            autoreset_mode=mode,
        )
    assert ours.metadata["autoreset_mode"] == theirs.metadata["autoreset_mode"] == mode
    o1, i1 = ours.reset(seed=11)
    o2, i2 = theirs.reset(seed=11)
    np.testing.assert_array_equal(o1, o2)
    _assert_same_infos(i1, i2, "reset")
    ours.single_action_space.seed(2)
    ends = finals = masked_resets = 0
    for t in range(steps):
        actions = np.stack([ours.single_action_space.sample() for _ in range(n)])
        r1 = ours.step(actions)
        r2 = theirs.step(actions)
        for name, a, b in zip(["obs", "rewards", "terminated", "truncated"], r1[:4], r2[:4]):
            assert a.dtype == b.dtype, f"step {t} {name}"
            np.testing.assert_array_equal(a, b, err_msg=f"step {t} {name}")
        _assert_same_infos(r1[4], r2[4], f"step {t} infos")
        done = r1[2] | r1[3]
        ends += int(done.sum())
        finals += int("final_obs" in r1[4])
        if mode == AutoresetMode.DISABLED and done.any():
            # Alternately seeded and not, as a training loop would.
            seed = [100 + t + i for i in range(n)] if t % 2 else None
            o1, i1 = ours.reset(seed=seed, options={"reset_mask": done})
            o2, i2 = theirs.reset(seed=seed, options={"reset_mask": done.copy()})
            np.testing.assert_array_equal(o1, o2)
            _assert_same_infos(i1, i2, f"step {t} masked reset")
            masked_resets += 1
    assert ends >= n, "no episode ended: autoreset was not exercised"
    assert (finals > 0) == (mode == AutoresetMode.SAME_STEP)
    assert (masked_resets > 0) == (mode == AutoresetMode.DISABLED)


def test_a_masked_reset_leaves_the_other_sub_envs_as_they_are():
    venv = bco.make_vec("bco/HalfCheetah-v5", num_envs=3, num_threads=1)
    venv.reset(seed=0)
    before, *_ = venv.step(np.zeros((3, 6), dtype=np.float32))
    obs, info = venv.reset(seed=5, options={"reset_mask": np.array([False, True, False])})
    np.testing.assert_array_equal(obs[[0, 2]], before[[0, 2]])
    np.testing.assert_array_equal(info["_x_position"], [False, True, False])
    single, _ = bco.BcoEnv("HalfCheetah-v5").reset(seed=6)  # sub-env 1 of seed 5
    np.testing.assert_array_equal(obs[1], single)
    # The others go on with their episodes.
    venv.step(np.zeros((3, 6), dtype=np.float32))


def test_gymnasium_make_vec_selects_the_autoreset_mode():
    venv = gym.make_vec("bco/CartPole-v1", num_envs=2, autoreset_mode=AutoresetMode.SAME_STEP)
    assert isinstance(venv.unwrapped, bco.BcoVectorEnv)
    assert venv.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    venv = gym.make_vec("bco/CartPole-v1", num_envs=2, autoreset_mode="Disabled")
    assert venv.metadata["autoreset_mode"] == AutoresetMode.DISABLED


def test_autoreset_errors_are_clear():
    with pytest.raises(ValueError, match="autoreset_mode.*SAME_STEP"):
        bco.make_vec("bco/CartPole-v1", num_envs=2, autoreset_mode="same")
    venv = bco.make_vec("bco/CartPole-v1", num_envs=2, autoreset_mode=AutoresetMode.DISABLED)
    venv.reset(seed=0)
    done = np.zeros(2, dtype=bool)
    while not done.any():
        last, _, te, tr, _ = venv.step(np.zeros(2, dtype=np.int64))
        done = te | tr
    with pytest.raises(ValueError, match="reset_mask"):
        venv.step(np.zeros(2, dtype=np.int64))
    with pytest.raises(TypeError, match="numpy array"):
        venv.reset(options={"reset_mask": [True, False]})
    with pytest.raises(ValueError, match=r"shape \(2,\)"):
        venv.reset(options={"reset_mask": np.array([True])})
    with pytest.raises(TypeError, match="dtype bool"):
        venv.reset(options={"reset_mask": np.array([1, 0])})
    with pytest.raises(ValueError, match="at least one"):
        venv.reset(options={"reset_mask": np.array([False, False])})
    with pytest.raises(ValueError, match="reset options"):
        venv.reset(options={"reset_mask": done, "low": 0.1})
    obs, _ = venv.reset(options={"reset_mask": done})
    # The refused step stepped no sub-env: the one still running is where it was.
    np.testing.assert_array_equal(obs[~done], last[~done])
    venv.step(np.zeros(2, dtype=np.int64))
