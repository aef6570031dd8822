"""bco.sb3: an SB3 VecEnv stepped in Rust gives what SB3's DummyVecEnv over bco's single env
gives, step for step (observations, float32 rewards, dones, infos with terminal_observation
and TimeLimit.truncated, reset_infos), with SB3's seeding; SB3's wrappers stack on it."""

import warnings

import gymnasium as gym
import numpy as np
import pytest

import bco

pytest.importorskip("stable_baselines3")

import bco.sb3  # noqa: E402
from stable_baselines3.common.vec_env import (  # noqa: E402
    DummyVecEnv,
    VecEnv,
    VecMonitor,
    VecNormalize,
)


def _assert_same_info(ours, theirs, where):
    assert list(ours) == list(theirs), f"{where}: keys {list(ours)} != {list(theirs)}"
    for k, v in theirs.items():
        if isinstance(v, np.ndarray):
            assert ours[k].dtype == v.dtype, f"{where}[{k!r}]"
            np.testing.assert_array_equal(ours[k], v, err_msg=f"{where}[{k!r}]")
        elif isinstance(v, dict):
            _assert_same_info(ours[k], v, f"{where}[{k!r}]")
        else:
            assert type(ours[k]) is type(v) and ours[k] == v, (
                f"{where}[{k!r}]: {ours[k]!r} != {v!r}"
            )


def _pair(env_id, n, limit, seed, wrap=lambda v: v):
    ours = bco.sb3.make_vec_env(
        f"bco/{env_id}", n_envs=n, num_threads=2, seed=seed, max_episode_steps=limit,
        monitor=False,
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        theirs = DummyVecEnv(
            [lambda: gym.make(f"bco/{env_id}", max_episode_steps=limit) for _ in range(n)]
        )
    theirs.seed(seed)
    return wrap(ours), wrap(theirs)


def _run_both(ours, theirs, steps, action_seed):
    space = theirs.action_space
    space.seed(action_seed)
    np.testing.assert_array_equal(ours.reset(), theirs.reset())
    for i in range(ours.num_envs):
        _assert_same_info(ours.reset_infos[i], theirs.reset_infos[i], f"reset_infos[{i}]")
    ends = 0
    for t in range(steps):
        actions = np.stack([space.sample() for _ in range(ours.num_envs)])
        o1, r1, d1, i1 = ours.step(actions)
        o2, r2, d2, i2 = theirs.step(actions)
        np.testing.assert_array_equal(o1, o2, err_msg=f"step {t} obs")
        assert o1.dtype == o2.dtype and r1.dtype == r2.dtype and d1.dtype == d2.dtype
        np.testing.assert_array_equal(r1, r2, err_msg=f"step {t} rewards")
        np.testing.assert_array_equal(d1, d2, err_msg=f"step {t} dones")
        for i in range(ours.num_envs):
            if "episode" in i2[i]:
                # VecMonitor: the wall time "t" differs; return and length do not.
                e1, e2 = i1[i].pop("episode"), i2[i].pop("episode")
                assert (e1["r"], e1["l"]) == (e2["r"], e2["l"]), f"step {t} episode"
            _assert_same_info(i1[i], i2[i], f"step {t} infos[{i}]")
            inner1, inner2 = ours.unwrapped, theirs.unwrapped
            _assert_same_info(inner1.reset_infos[i], inner2.reset_infos[i], f"step {t} reset")
        ends += int(d1.sum())
    return ends


@pytest.mark.parametrize("env_id,limit", [("CartPole-v1", 30), ("HalfCheetah-v5", 25)])
def test_equals_dummy_vec_env_step_for_step(env_id, limit):
    ours, theirs = _pair(env_id, 3, limit, seed=4)
    assert isinstance(ours, VecEnv)
    ends = _run_both(ours, theirs, 120, action_seed=1)
    assert ends >= 3


def test_vec_monitor_and_vec_normalize_stack_on_it():
    def wrap(v):
        return VecNormalize(VecMonitor(v), gamma=0.99)

    ours, theirs = _pair("CartPole-v1", 2, 50, seed=9, wrap=wrap)
    assert _run_both(ours, theirs, 150, action_seed=3) >= 2
    np.testing.assert_array_equal(ours.obs_rms.mean, theirs.obs_rms.mean)


def test_make_vec_env_is_monitored_and_seeded_as_sb3s():
    venv = bco.sb3.make_vec_env("bco/CartPole-v1", n_envs=2, seed=5)
    assert isinstance(venv, VecMonitor)
    first = venv.reset()
    again = bco.sb3.make_vec_env("bco/CartPole-v1", n_envs=2, seed=5).reset()
    np.testing.assert_array_equal(first, again)
    # Seeds are used once: a second reset continues the streams.
    assert not np.array_equal(venv.reset(), first)
    # seed=None: a random seed, as SB3 draws it (sub-envs differ).
    a = bco.sb3.make_vec_env("bco/CartPole-v1", n_envs=2, seed=None).reset()
    assert not np.array_equal(a[0], a[1])
    for _ in range(40):
        _, _, dones, infos = venv.step(np.zeros(2, dtype=np.int64))
        if dones.any():
            i = int(np.flatnonzero(dones)[0])
            assert set(infos[i]["episode"]) == {"r", "l", "t"}
            break
    else:
        pytest.fail("no episode ended in 40 steps of action 0")


def test_sub_env_methods_are_refused_clearly():
    venv = bco.sb3.make_vec_env("bco/CartPole-v1", n_envs=2, seed=0, monitor=False)
    assert venv.get_attr("render_mode") == [None, None]
    with pytest.raises(AttributeError, match="DummyVecEnv"):
        venv.env_method("render")
    with pytest.raises(AttributeError, match="DummyVecEnv"):
        venv.set_attr("x", 1)
    venv.set_options({"low": 0.1})
    with pytest.raises(ValueError, match="reset options"):
        venv.reset()
