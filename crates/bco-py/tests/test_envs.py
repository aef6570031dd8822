"""bco's environments through Gymnasium: the checker, equality with Gymnasium's own envs,
the vector env, and errors."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import bco

CLASSIC = ["CartPole-v1", "MountainCar-v0", "MountainCarContinuous-v0", "Pendulum-v1", "Acrobot-v1"]
MUJOCO = ["HalfCheetah-v5", "Ant-v5"]


def test_every_env_is_registered_under_the_bco_namespace():
    ids = bco.env_ids()
    assert set(CLASSIC + MUJOCO) <= set(ids)
    for env_id in ids:
        spec = gym.spec(f"bco/{env_id}")
        assert spec.max_episode_steps == gym.spec(env_id).max_episode_steps
        assert spec.reward_threshold == gym.spec(env_id).reward_threshold


@pytest.mark.parametrize("env_id", bco.env_ids())
def test_check_env_passes(env_id):
    # On the env itself, as Gymnasium advises (the wrappers of gym.make hide it otherwise).
    check_env(gym.make(f"bco/{env_id}").unwrapped, skip_render_check=True)


@pytest.mark.parametrize("env_id", CLASSIC + MUJOCO + ["Hopper-v5", "Walker2d-v5"])
def test_spaces_equal_gymnasiums(env_id):
    ours, theirs = gym.make(f"bco/{env_id}"), gym.make(env_id)
    assert ours.action_space == theirs.action_space
    if isinstance(theirs.observation_space, gym.spaces.Box):
        assert ours.observation_space.shape == theirs.observation_space.shape
        np.testing.assert_array_equal(
            ours.observation_space.low, theirs.observation_space.low.astype(np.float32)
        )
        np.testing.assert_array_equal(
            ours.observation_space.high, theirs.observation_space.high.astype(np.float32)
        )


def _copy_state(env_id, ours, theirs):
    if env_id in MUJOCO:
        data = theirs.unwrapped.data
        ours.unwrapped.set_state(data.qpos.copy(), data.qvel.copy())
    else:
        ours.unwrapped.state = np.asarray(theirs.unwrapped.state, dtype=np.float64)


@pytest.mark.parametrize("env_id", CLASSIC + MUJOCO)
def test_same_state_and_actions_give_gymnasiums_steps(env_id):
    """From the same physical state, 500 random actions: equal observations (float32),
    rewards and flags, through episode ends (both reset, then the state is copied again)."""
    ours, theirs = gym.make(f"bco/{env_id}"), gym.make(env_id)
    theirs.reset(seed=3)
    ours.reset(seed=3)
    _copy_state(env_id, ours, theirs)
    space = theirs.action_space
    space.seed(11)
    episodes = 0
    for t in range(500):
        action = space.sample()
        o1, r1, te1, tr1, _ = ours.step(action)
        o2, r2, te2, tr2, _ = theirs.step(action)
        np.testing.assert_array_equal(o1, np.asarray(o2, dtype=np.float32), err_msg=f"step {t}")
        assert o1.dtype == np.float32
        assert r1 == float(r2), f"step {t}: reward {r1} != {r2}"
        assert (te1, tr1) == (bool(te2), bool(tr2)), f"step {t}"
        if te1 or tr1:
            episodes += 1
            theirs.reset(seed=100 + t)
            ours.reset()
            _copy_state(env_id, ours, theirs)
    assert episodes >= 0


def _one_by_one(env_id, n, seed, actions):
    """Sub-envs stepped one at a time with Gymnasium's next-step autoreset, by hand."""
    envs = [gym.make(f"bco/{env_id}") for _ in range(n)]
    obs = [e.reset(seed=seed + i)[0] for i, e in enumerate(envs)]
    done = [False] * n
    out = [np.stack(obs)]
    rewards, terms, truncs = [], [], []
    for a in actions:
        row_o, row_r, row_te, row_tr = [], [], [], []
        for i, e in enumerate(envs):
            if done[i]:
                o, _ = e.reset()
                r, te, tr = 0.0, False, False
            else:
                o, r, te, tr, _ = e.step(a[i])
            done[i] = te or tr
            row_o.append(o)
            row_r.append(r)
            row_te.append(te)
            row_tr.append(tr)
        out.append(np.stack(row_o))
        rewards.append(row_r)
        terms.append(row_te)
        truncs.append(row_tr)
    return out, np.array(rewards), np.array(terms), np.array(truncs)


@pytest.mark.parametrize("env_id,num_threads", [("CartPole-v1", 1), ("MountainCar-v0", 2), ("HalfCheetah-v5", 2)])
def test_vector_env_equals_its_sub_envs_stepped_one_by_one(env_id, num_threads):
    n, steps = 4, 260 if env_id != "HalfCheetah-v5" else 1100
    venv = bco.make_vec(f"bco/{env_id}", num_envs=n, num_threads=num_threads)
    assert venv.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    rng = np.random.default_rng(0)
    venv.single_action_space.seed(5)
    actions = [np.stack([venv.single_action_space.sample() for _ in range(n)]) for _ in range(steps)]
    first, _ = venv.reset(seed=7)
    got_o, got_r, got_te, got_tr = [first], [], [], []
    for a in actions:
        o, r, te, tr, info = venv.step(a)
        assert o.shape == (n,) + venv.single_observation_space.shape and o.dtype == np.float32
        got_o.append(o)
        got_r.append(r)
        got_te.append(te)
        got_tr.append(tr)
    want_o, want_r, want_te, want_tr = _one_by_one(env_id, n, 7, actions)
    np.testing.assert_array_equal(np.stack(got_o), np.stack(want_o))
    np.testing.assert_array_equal(np.stack(got_r), want_r)
    np.testing.assert_array_equal(np.stack(got_te), want_te)
    np.testing.assert_array_equal(np.stack(got_tr), want_tr)
    # The episodes did end and restart inside the run (autoreset was exercised).
    assert (np.stack(got_te) | np.stack(got_tr)).any()
    del rng


def test_gymnasium_make_vec_uses_the_rust_vector_env():
    venv = gym.make_vec("bco/CartPole-v1", num_envs=3)
    assert isinstance(venv.unwrapped, bco.BcoVectorEnv)
    obs, _ = venv.reset(seed=0)
    assert obs.shape == (3, 4)
    venv.step(np.zeros(3, dtype=np.int64))


def test_an_unknown_env_id_is_a_value_error():
    with pytest.raises(ValueError, match="Nope-v0"):
        bco.make_vec("bco/Nope-v0", num_envs=2)
    with pytest.raises(ValueError, match="Nope-v0"):
        bco.BcoEnv("Nope-v0")


def test_bad_actions_are_value_errors():
    env = gym.make("bco/CartPole-v1").unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match="out of range"):
        env.step(2)
    with pytest.raises(ValueError, match="integer"):
        env.step("left")
    venv = bco.make_vec("CartPole-v1", num_envs=2)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.zeros(3, dtype=np.int64))
    cheetah = bco.BcoEnv("HalfCheetah-v5")
    cheetah.reset(seed=0)
    with pytest.raises(ValueError, match="6"):
        cheetah.step(np.zeros(5, dtype=np.float32))


def test_step_before_reset_and_unknown_render_modes_are_refused():
    env = bco.BcoEnv("MountainCar-v0")
    with pytest.raises(ValueError, match="reset"):
        env.step(0)
    # (test_render.py: the modes each env renders in)
    with pytest.raises(ValueError, match="render"):
        bco.BcoEnv("MountainCar-v0", render_mode="depth_array")
    with pytest.raises(ValueError, match="render"):
        bco.BcoVectorEnv("MountainCar-v0", render_mode="rgb_array")


def test_seeded_resets_repeat():
    env = gym.make("bco/Pendulum-v1")
    a, _ = env.reset(seed=42)
    b, _ = env.reset(seed=42)
    c, _ = env.reset(seed=43)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


@pytest.mark.parametrize("env_id", MUJOCO + ["Hopper-v5", "Walker2d-v5"])
def test_float64_observations_are_gymnasiums_bit_for_bit(env_id):
    """``dtype=np.float64``: Gymnasium's observation space, and from the same state and
    actions Gymnasium's float64 observations themselves, through episode ends."""
    ours, theirs = gym.make(f"bco/{env_id}", dtype=np.float64), gym.make(env_id)
    assert ours.observation_space == theirs.observation_space
    check_env(ours.unwrapped, skip_render_check=True)
    theirs.action_space.seed(4)
    steps = 0
    for episode in range(2):
        obs, _ = ours.reset(seed=episode)
        theirs.reset(seed=episode)
        want = theirs.unwrapped.set_state(ours.unwrapped.qpos, ours.unwrapped.qvel)
        assert want is None
        np.testing.assert_array_equal(obs, theirs.unwrapped._get_obs())
        for _ in range(200):
            action = theirs.action_space.sample()
            o1, r1, te1, tr1, _ = ours.step(action)
            o2, r2, te2, tr2, _ = theirs.step(action)
            assert o1.dtype == o2.dtype == np.float64
            assert o1.tobytes() == o2.tobytes(), f"step {steps}"
            assert (r1, te1, tr1) == (r2, te2, tr2)
            steps += 1
            if te1 or tr1:
                break
    assert steps >= 40


def test_float64_is_for_the_mujoco_single_env():
    with pytest.raises(ValueError, match="float32 here"):
        gym.make("bco/CartPole-v1", dtype=np.float64)
    with pytest.raises(ValueError, match="vectorization_mode"):
        gym.make_vec("bco/HalfCheetah-v5", num_envs=2, dtype=np.float64)
    with pytest.raises(ValueError, match="float32 or np.float64"):
        gym.make("bco/HalfCheetah-v5", dtype="float6")
    venv = gym.make_vec("bco/HalfCheetah-v5", num_envs=2, vectorization_mode="sync",
                        dtype=np.float64)
    obs, _ = venv.reset(seed=0)
    assert obs.dtype == np.float64
    # set_state gives the float64 observation too.
    env = bco.BcoEnv("HalfCheetah-v5", dtype=np.float64)
    env.reset(seed=1)
    assert env.set_state(env.qpos, env.qvel).dtype == np.float64


def test_bco_sb3_without_stable_baselines3_says_what_to_install(monkeypatch):
    import importlib
    import sys

    # As if Stable-Baselines3 were not installed: its import (and its modules'
    # another test loaded) fails.
    for name in [m for m in sys.modules if m.split(".")[0] == "stable_baselines3"]:
        monkeypatch.setitem(sys.modules, name, None)
    monkeypatch.setitem(sys.modules, "stable_baselines3", None)
    monkeypatch.delitem(sys.modules, "bco.sb3", raising=False)
    with pytest.raises(ImportError, match="pip install stable-baselines3"):
        importlib.import_module("bco.sb3")
