"""bco trains on the user's own Gymnasium environment (point_mass.py, a task that
ships nowhere else): Minari demonstrations of it, BCO* from Python and from the CLI alike, the
other learners end to end, NumPy episodes, an env that raises, env kwargs in the config."""

import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

TESTS = Path(__file__).resolve().parent
if str(TESTS) not in sys.path:
    sys.path.insert(0, str(TESTS))

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402

import bco  # noqa: E402
import point_mass  # noqa: E402
from conftest import bco_cli  # noqa: E402

PY_ENV = "py:point_mass:PointMass-v0"

# Small networks and budgets: the whole file runs in about a minute on 2 cores.
NET = {"hidden": [64, 64], "max_epochs": 100, "patience": 10}
TINY_NET = {"hidden": [16, 16], "max_epochs": 20, "patience": 5}
NORMALIZATION = {"normalization": {"episodes": 50}}

# BCO* from 1 labeled demonstration of 20. A policy cloned from one episode (one goal) drives
# into a wall, where a step moves nowhere whatever the action; the rollouts' Gaussian noise
# gives the inverse model the actions' whole range. A PyTorch emulation of these settings (the
# same nets, inputs and standardization; 10 evaluation episodes): -0.5 at iteration 0, about
# 0.9 at iteration 2 and 0.95 at iteration 3 (without the noise: 0.4 and 0.94).
STAR = {
    "bco_star": {
        "max_iterations": 3,
        "patience": 0,
        "rollouts_per_iteration": 25,
        "exploration_noise_variance": 0.1,
        "eval_episodes": 20,
        "policy_net": NET,
        "inverse_net": NET,
    },
    **NORMALIZATION,
}

# BCO* only to see that it runs (a couple of seconds).
TINY_STAR = {
    "bco_star": {
        "max_iterations": 1,
        "patience": 0,
        "rollouts_per_iteration": 3,
        "eval_episodes": 3,
        "policy_net": TINY_NET,
        "inverse_net": TINY_NET,
    },
    "normalization": {"episodes": 10},
}

NUMBERS = [
    "iteration", "env_steps", "eval_steps", "return_mean", "return_std", "normalized_reward",
    "label_accuracy", "label_mse", "policy_epochs", "inverse_epochs",
]


def _numbers(rows):
    return [[r.get(k) for k in NUMBERS] for r in rows]


def _cli(*args: str) -> subprocess.CompletedProcess:
    """`bco ARGS` with point_mass importable (the CLI's Python imports it for `py:` envs)."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        [str(TESTS)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else [])
    )
    done = subprocess.run(
        [bco_cli(), *args], capture_output=True, text=True, timeout=600, env=env, cwd=TESTS
    )
    assert done.returncode == 0, f"bco {' '.join(args)}: {done.returncode}\n{done.stderr}"
    return done


def _expert_episode(env_id: str, seed: int, steps: int, **kwargs):
    """One episode of the scripted expert, cut after ``steps`` steps, as arrays."""
    env = gym.make(env_id, **kwargs)
    discrete = isinstance(env.action_space, gym.spaces.Discrete)
    obs, _ = env.reset(seed=seed)
    observations, actions, rewards = [obs], [], []
    for _ in range(steps):
        action = point_mass.expert_action(obs, discrete)
        obs, reward, terminated, truncated, _ = env.step(action)
        observations.append(obs)
        actions.append(action)
        rewards.append(reward)
        if terminated or truncated:
            break
    return {
        "observations": np.stack(observations),
        "actions": np.asarray(actions),
        "rewards": np.asarray(rewards),
    }


# --- Fixtures: Minari datasets recorded by Minari's own DataCollector -----------------------


@pytest.fixture(scope="session")
def minari_datasets(tmp_path_factory):
    """$MINARI_DATASETS_PATH in a temporary folder for the session."""
    pytest.importorskip("minari")
    before = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(tmp_path_factory.mktemp("minari"))
    yield Path(os.environ["MINARI_DATASETS_PATH"])
    if before is None:
        os.environ.pop("MINARI_DATASETS_PATH", None)
    else:
        os.environ["MINARI_DATASETS_PATH"] = before


@pytest.fixture(scope="session")
def point_mass_dataset(minari_datasets):
    """20 episodes of the scripted expert on PointMass-v0, a minari.MinariDataset."""
    return point_mass.record_demos("PointMass-v0", 20, 0, "pointmass/expert-v0")


@pytest.fixture(scope="session")
def point_mass_demos(point_mass_dataset):
    return bco.Demonstrations.from_minari(point_mass_dataset)


@pytest.fixture(scope="session")
def point_mass_demos_dir(point_mass_demos, tmp_path_factory) -> bco.Demonstrations:
    """The same, saved as a Minari folder (what the CLI reads)."""
    return point_mass_demos.save(tmp_path_factory.mktemp("demos") / "pointmass")


@pytest.fixture(scope="session")
def discrete_demos(minari_datasets):
    return bco.Demonstrations.from_minari(
        point_mass.record_demos("PointMassDiscrete-v0", 20, 0, "pointmass/discrete-expert-v0")
    )


# --- The env itself (no bco needed) -------------------------------------------------------


@pytest.mark.parametrize(
    "env_id", ["PointMass-v0", "PointMassDiscrete-v0", "ExplodingPointMass-v0", "Constant-v0"]
)
def test_the_envs_pass_gymnasiums_checker(env_id):
    env = gym.make(env_id)
    check_env(env.unwrapped)
    assert env.spec.max_episode_steps == (1000 if env_id == "Constant-v0" else 50)


def test_point_mass_dynamics_kwargs_and_expert():
    env = gym.make("PointMass-v0")
    obs, _ = env.reset(seed=3)
    again, _ = gym.make("PointMass-v0").reset(seed=3)
    np.testing.assert_array_equal(obs, again)
    assert obs.dtype == np.float32 and obs.shape == (4,) and np.all(np.abs(obs) <= 1)
    nxt, reward, terminated, truncated, _ = env.step(np.array([5.0, -5.0], dtype=np.float32))
    np.testing.assert_allclose(nxt[:2], np.clip(obs[:2] + [0.1, -0.1], -1, 1), atol=1e-6)
    np.testing.assert_array_equal(nxt[2:], obs[2:])
    assert reward == pytest.approx(-np.linalg.norm(nxt[:2] - nxt[2:]), abs=1e-6)
    assert not terminated and not truncated
    # speed=0.2 is another env, recorded in its spec's kwargs.
    fast = gym.make("PointMass-v0", speed=0.2)
    assert fast.spec.kwargs == {"speed": 0.2}
    fast.reset(seed=3)
    moved, *_ = fast.step(np.array([1.0, 0.0], dtype=np.float32))
    assert moved[0] == pytest.approx(min(obs[0] + 0.2, 1.0), abs=1e-6)
    # The discrete moves: stay, +x, -x, +y, -y.
    d = gym.make("PointMassDiscrete-v0")
    obs, _ = d.reset(seed=1)
    for action, delta in [(0, (0, 0)), (1, (0.1, 0)), (2, (-0.1, 0)), (3, (0, 0.1)), (4, (0, -0.1))]:
        nxt, *_ = d.step(action)
        np.testing.assert_allclose(nxt[:2], np.clip(obs[:2] + delta, -1, 1), atol=1e-6)
        obs = nxt
    # The expert reaches the goal and stays; random actions do far worse.
    for env_id in ("PointMass-v0", "PointMassDiscrete-v0"):
        expert = _expert_episode(env_id, seed=0, steps=50)
        assert len(expert["rewards"]) == 50
        assert expert["rewards"][-1] > -0.06, env_id


def test_exploding_point_mass_raises_in_its_7th_episode_only_while_switched_on(monkeypatch):
    monkeypatch.setattr(point_mass, "EXPLODE", True)
    monkeypatch.setattr(point_mass, "EPISODES", 0)
    env = gym.make("ExplodingPointMass-v0")
    for episode in range(1, 7):
        env.reset(seed=episode)
        env.step(env.action_space.sample())
    env.reset(seed=7)
    with pytest.raises(RuntimeError, match="boom at episode 7"):
        env.step(env.action_space.sample())
    monkeypatch.setattr(point_mass, "EXPLODE", False)
    env.step(env.action_space.sample())


def test_minari_data_collector_records_the_expert(point_mass_dataset):
    assert point_mass_dataset.total_episodes == 20 and point_mass_dataset.total_steps == 1000
    assert point_mass_dataset.spec.env_spec.id == "PointMass-v0"
    episodes = list(point_mass_dataset.iterate_episodes())
    assert episodes[0].observations.shape == (51, 4) and episodes[0].actions.shape == (50, 2)
    returns = [float(e.rewards.sum()) for e in episodes]
    assert -15 < np.mean(returns) < -2, returns


# --- bco on the user's env -----------------------------------------------------------------


def test_bco_star_learns_point_mass_from_python_and_the_cli_alike(point_mass_demos_dir, tmp_path):
    demos = point_mass_demos_dir
    assert len(demos) == 20 and demos.is_labeled and demos.total_steps == 1000
    run = bco.train(
        "bco-star", env=PY_ENV, demos=demos, labeled=1, seed=0, out=tmp_path / "py",
        threads=1, config=STAR, verbose=0,
    )
    rows = run.progress
    assert [r["iteration"] for r in rows] == [0, 1, 2, 3]
    assert rows[-1]["normalized_reward"] >= 0.8, rows
    assert rows[-1]["normalized_reward"] > rows[0]["normalized_reward"] + 0.3, rows
    # The unlabeled demonstrations' actions, inferred by the inverse model, near the truth.
    assert rows[-1]["label_mse"] is not None and rows[-1]["label_mse"] < 0.1, rows
    assert run.config["env"] == PY_ENV
    # Normalized reward 0: the random policy on this env; 1: the demonstrations' mean return.
    norm = run.summary["normalization"]
    assert norm["expert_return"] == pytest.approx(float(demos.returns.mean()), rel=1e-6)
    assert -70 < norm["random_return"] < -35, norm
    # The same experiment from the CLI (`bco run` of the config bco.train wrote).
    cli_config = tmp_path / "cli.toml"
    cli_config.write_text((run.path / "config.toml").read_text())
    _cli("--threads", "1", "run", str(cli_config), "--out", str(tmp_path / "cli"))
    assert _numbers(bco.Run(tmp_path / "cli").progress) == _numbers(rows)
    # The policy acts on the env's observations.
    obs, _ = gym.make("PointMass-v0").reset(seed=0)
    action, _ = run.policy.predict(obs, deterministic=True)
    assert action.shape == (2,)


def test_bco_train_on_the_cli_takes_the_py_form(point_mass_demos_dir, tmp_path):
    """`bco train --env py:MODULE:ID` and bco.train with the same flags: the same config and
    the same numbers (iteration 0 only, bco's default networks)."""
    flags = {"max_iterations": 0, "eval_episodes": 3}
    run = bco.train(
        "bco-star", env=PY_ENV, demos=point_mass_demos_dir, labeled=1, seed=0,
        out=tmp_path / "py", threads=1, verbose=0, **flags,
    )
    _cli(
        "--threads", "1", "train", "--algo", "bco-star", "--env", PY_ENV,
        "--demos", str(point_mass_demos_dir.path), "--labeled", "1", "--seed", "0",
        "--out", str(tmp_path / "cli"), "--max-iterations", "0", "--eval-episodes", "3",
    )
    cli = bco.Run(tmp_path / "cli")
    assert cli.config["env"] == run.config["env"] == PY_ENV
    assert cli.config == run.config
    assert _numbers(cli.progress) == _numbers(run.progress)
    assert len(run.progress) == 1


def test_a_registered_id_and_the_py_forms_name_the_same_env(point_mass_demos, tmp_path):
    """A Gymnasium id registered in this process (not one of bco's) is recorded as
    ``py:ID``; a zero-argument callable as its spec's id (and kwargs)."""
    by_id = bco.train(
        "bco-star", env="PointMass-v0", demos=point_mass_demos, labeled=1, seed=0,
        out=tmp_path / "id", threads=1, config=TINY_STAR, verbose=0,
    )
    assert by_id.config["env"] == "py:PointMass-v0"
    by_callable = bco.train(
        "bco-star", env=lambda: gym.make("PointMass-v0"), demos=point_mass_demos, labeled=1,
        seed=0, out=tmp_path / "callable", threads=1, config=TINY_STAR, verbose=0,
    )
    assert by_callable.config["env"] == "py:PointMass-v0"
    assert _numbers(by_callable.progress) == _numbers(by_id.progress)


ALGOS = {
    "bc": (5, {"bc": {"eval_episodes": 5, "policy_net": NET}}),
    "bco": (1, {"bco": {"pre_demo_steps": 1000, "eval_episodes": 5,
                        "policy_net": NET, "inverse_net": NET}}),
    "gaifo": (0, {"gaifo": {"ppo": {"n_envs": 2, "n_steps": 64, "n_epochs": 2, "batch_size": 64},
                            "total_steps": 256, "rounds_per_iteration": 1,
                            "demo_batch_size": 32, "eval_episodes": 2}}),
    "value-dice": (5, {"value_dice": {"hidden": [16, 16], "batch_size": 32, "updates_per_step": 1,
                                      "total_steps": 300, "random_steps": 100,
                                      "start_training_steps": 50, "steps_per_iteration": 100,
                                      "eval_episodes": 1}}),
}


@pytest.mark.parametrize("algo", sorted(ALGOS))
def test_every_learner_runs_on_the_users_env(algo, point_mass_demos, tmp_path):
    labeled, config = ALGOS[algo]
    run = bco.train(
        algo, env="PointMass-v0", demos=point_mass_demos, labeled=labeled, seed=0,
        out=tmp_path / algo, threads=1, config={**config, **NORMALIZATION}, verbose=0,
    )
    assert (run.path / "summary.json").is_file()
    summary = run.summary
    assert summary["algo"] == algo and summary["env"] == "py:PointMass-v0"
    rows = run.progress
    assert rows and all(math.isfinite(r["normalized_reward"]) for r in rows), rows
    obs, _ = gym.make("PointMass-v0").reset(seed=0)
    action, _ = run.policy.predict(obs, deterministic=True)
    assert action.shape == (2,) and np.all(np.abs(action) <= 1)


def test_bco_star_on_the_discrete_variant(discrete_demos, tmp_path):
    assert len(discrete_demos) == 20 and discrete_demos.env_id.endswith("PointMassDiscrete-v0")
    config = {
        "bco_star": {**STAR["bco_star"], "max_iterations": 2, "exploration_epsilon": 0.2},
        **NORMALIZATION,
    }
    del config["bco_star"]["exploration_noise_variance"]
    run = bco.train(
        "bco-star", env="py:point_mass:PointMassDiscrete-v0", demos=discrete_demos, labeled=1,
        seed=0, out=tmp_path / "run", threads=1, config=config, verbose=0,
    )
    rows = run.progress
    assert (run.path / "summary.json").is_file() and len(rows) == 3
    assert rows[-1]["label_accuracy"] is not None, rows
    assert max(r["normalized_reward"] for r in rows[1:]) > rows[0]["normalized_reward"], rows
    obs, _ = gym.make("PointMassDiscrete-v0").reset(seed=0)
    action, _ = run.policy.predict(obs, deterministic=True)
    assert action.shape == () and 0 <= int(action) < 5


# --- Demonstrations from the user's own arrays ---------------------------------------------


def test_from_episodes_takes_ragged_and_observation_only_episodes(tmp_path):
    full = _expert_episode("PointMass-v0", seed=0, steps=50)
    episodes = [
        full,  # 50 steps, with its actions (the labeled one)
        {k: v for k, v in _expert_episode("PointMass-v0", 1, 31).items() if k != "actions"},
        {"observations": _expert_episode("PointMass-v0", 2, 12)["observations"]},
        {**_expert_episode("PointMass-v0", 3, 50), "actions": None},
    ]
    demos = bco.Demonstrations.from_episodes("PointMass-v0", episodes)
    assert len(demos) == 4 and demos.total_steps == 50 + 31 + 12 + 50 and not demos.is_labeled
    assert demos[0].actions.shape == (50, 2) and demos[1].actions is None
    assert demos[2].actions is None and demos[3].actions is None
    assert [len(e) for e in demos] == [50, 31, 12, 50]
    assert demos[2].truncations[-1] and demos.returns[2] == 0.0
    np.testing.assert_allclose(
        demos.returns[:2], [full["rewards"].sum(), episodes[1]["rewards"].sum()]
    )
    np.testing.assert_array_equal(demos[1].observations, episodes[1]["observations"])
    # BCO* learns from them: episode 0 labeled, the others observation-only.
    run = bco.train(
        "bco-star", env="PointMass-v0", demos=demos, labeled=1, seed=0, out=tmp_path / "run",
        threads=1, config=TINY_STAR, verbose=0, expert="demos",
    )
    assert len(run.progress) == 2 and (run.path / "summary.json").is_file()
    # In-memory demonstrations are cached under a folder name without the id's colon.
    cached = Path(run.config["demos"]).name
    assert cached.startswith("py_PointMass-v0-") and ":" not in cached, cached


def test_from_episodes_takes_parallel_lists_of_observations_and_actions():
    """Parallel lists: observations=[...], actions=[a0, None, None]."""
    eps = [_expert_episode("PointMass-v0", seed, 20 + 5 * seed) for seed in range(3)]
    demos = bco.Demonstrations.from_episodes(
        "PointMass-v0",
        observations=[e["observations"] for e in eps],
        actions=[eps[0]["actions"], None, None],
        rewards=[e["rewards"] for e in eps],
    )
    assert [len(e) for e in demos] == [20, 25, 30]
    assert demos[0].actions is not None and demos[1].actions is None
    np.testing.assert_allclose(demos.returns, [e["rewards"].sum() for e in eps])
    with pytest.raises(ValueError, match="3 episodes of observations but 2 of actions"):
        bco.Demonstrations.from_episodes(
            "PointMass-v0", observations=[e["observations"] for e in eps], actions=[None, None]
        )


@pytest.mark.parametrize(
    "space, words",
    [
        (gym.spaces.Dict({"x": gym.spaces.Box(-1, 1, (2,))}), "Dict"),
        (gym.spaces.MultiDiscrete([3, 3]), "MultiDiscrete"),
        (gym.spaces.Discrete(3, start=1), "starts at 1"),
    ],
)
def test_a_space_bco_cannot_take_is_named(space, words):
    def make():
        env = gym.make("PointMass-v0")
        env.unwrapped.action_space = space
        env.action_space = space
        return env

    with pytest.raises(ValueError, match=words):
        bco.evaluate(make, episodes=1)


def test_an_env_made_without_gymnasium_make_is_refused():
    with pytest.raises(ValueError, match="no spec"):
        bco.evaluate(lambda: point_mass.PointMass(), episodes=1)


def test_an_env_without_a_time_limit_is_refused():
    with pytest.raises(ValueError, match="no time limit"):
        bco.evaluate(lambda: gym.make("PointMass-v0", max_episode_steps=None).unwrapped, episodes=1)
    # With a spec but no limit.
    with pytest.raises(ValueError, match="no time limit"):
        gym.register("Unlimited-v0", entry_point="point_mass:PointMass")
        bco.evaluate("Unlimited-v0", episodes=1)


def test_evaluate_measures_the_random_policy_on_the_users_env_as_the_cli_does():
    got = bco.evaluate("py:point_mass:PointMass-v0", "random", episodes=20, seed=1)
    assert got["episodes"] == 20 and got["steps"] == 1000
    out = _cli("eval", "--env", PY_ENV, "--policy", "random", "--episodes", "20",
               "--seed", "1").stdout
    assert f"return {got['mean']:.2f}" in out, (got, out)


def test_bco_star_refuses_demonstrations_without_any_actions(tmp_path):
    episodes = [
        {"observations": _expert_episode("PointMass-v0", seed, 50)["observations"]}
        for seed in range(3)
    ]
    demos = bco.Demonstrations.from_episodes("PointMass-v0", episodes)
    assert not demos.is_labeled and all(e.actions is None for e in demos)
    with pytest.raises(ValueError, match="episode 0 has no actions, but a labeled episode needs"):
        bco.train("bco-star", env="PointMass-v0", demos=demos, labeled=1, seed=0,
                  out=tmp_path / "a", threads=1, config=TINY_STAR, verbose=0)
    with pytest.raises(ValueError, match="needs at least one labeled demonstration"):
        bco.train("bco-star", env="PointMass-v0", demos=demos, labeled=0, seed=0,
                  out=tmp_path / "b", threads=1, config=TINY_STAR, verbose=0)


def test_from_episodes_names_the_episode_and_step_of_a_nan():
    episodes = [_expert_episode("PointMass-v0", seed, 20) for seed in range(3)]
    episodes[1]["observations"] = episodes[1]["observations"].copy()
    episodes[1]["observations"][7, 2] = np.nan
    with pytest.raises(ValueError, match=r"episode 1, step 7: observations contain NaN"):
        bco.Demonstrations.from_episodes("PointMass-v0", episodes)
    episodes[1]["observations"][7, 2] = np.inf
    with pytest.raises(ValueError, match=r"episode 1, step 7: observations contain NaN or inf"):
        bco.Demonstrations.from_episodes("PointMass-v0", episodes)
    # The wrong width for this env's observations.
    with pytest.raises(ValueError, match="episode 0: observations have 3 columns"):
        bco.Demonstrations.from_episodes("PointMass-v0", [{"observations": np.zeros((5, 3))}])


# --- An env that raises; env kwargs --------------------------------------------------------

EXPLODING = {
    # 1 episode for the normalization, then per iteration 2 to evaluate and 3 rollouts: the
    # process's 7th episode of the env is iteration 1's first evaluation episode, after
    # iteration 0 is committed.
    "bco_star": {**TINY_STAR["bco_star"], "max_iterations": 2, "rollouts_per_iteration": 3,
                 "eval_episodes": 2},
    "normalization": {"episodes": 1},
}


def test_an_exception_in_the_users_env_reaches_the_caller_and_the_run_resumes(
    point_mass_dataset, monkeypatch, tmp_path
):
    episodes = list(point_mass_dataset.iterate_episodes())
    demos = bco.Demonstrations.from_episodes("ExplodingPointMass-v0", episodes)

    def star(out):
        return bco.train(
            "bco-star", env="ExplodingPointMass-v0", demos=demos, labeled=1, seed=0,
            out=out, threads=1, config=EXPLODING, verbose=0,
        )

    monkeypatch.setattr(point_mass, "EXPLODE", False)
    whole = star(tmp_path / "whole")
    assert len(whole.progress) == 3
    monkeypatch.setattr(point_mass, "EXPLODE", True)
    monkeypatch.setattr(point_mass, "EPISODES", 0)
    with pytest.raises(RuntimeError, match="boom at episode 7") as raised:
        star(tmp_path / "cut")
        pytest.fail("the env never raised")
    # The exception itself, with the traceback into the env's step.
    assert any(entry.name == "step" and "point_mass" in str(entry.path)
               for entry in raised.traceback), raised.traceback
    # Iteration 0 was committed before the env raised; the run resumes from there.
    assert len(bco.Run(tmp_path / "cut").progress) == 1
    monkeypatch.setattr(point_mass, "EXPLODE", False)
    resumed = star(tmp_path / "cut")
    assert _numbers(resumed.progress) == _numbers(whole.progress)
    last = resumed.summary["last"]
    assert last["normalized_reward"] == whole.summary["last"]["normalized_reward"]


def test_a_run_records_its_envs_kwargs_and_refuses_others(point_mass_demos, tmp_path):
    out = tmp_path / "run"

    def star(speed):
        return bco.train(
            "bco-star", env=lambda: gym.make("PointMass-v0", speed=speed), demos=point_mass_demos,
            labeled=1, seed=0, out=out, threads=1, config=TINY_STAR, verbose=0,
        )

    run = star(0.2)
    config = run.config
    assert config["env"] == "py:PointMass-v0"
    kwargs = config["env_kwargs"]
    assert (json.loads(kwargs) if isinstance(kwargs, str) else kwargs) == {"speed": 0.2}
    assert 'env_kwargs = ' in (run.path / "config.toml").read_text()
    # The same kwargs resume the finished run; others are refused.
    assert _numbers(star(0.2).progress) == _numbers(run.progress)
    with pytest.raises(ValueError, match="different config"):
        star(0.1)
    # Faster moves: another env, other numbers.
    other = bco.train(
        "bco-star", env=lambda: gym.make("PointMass-v0", speed=0.1), demos=point_mass_demos,
        labeled=1, seed=0, out=tmp_path / "slow", threads=1, config=TINY_STAR, verbose=0,
    )
    assert _numbers(other.progress) != _numbers(run.progress)


def test_the_cli_trains_an_expert_and_collects_demonstrations_on_the_users_env(tmp_path):
    """`bco expert train` and `bco demos collect` with `--env py:MODULE:ID`: an expert of the
    user's env, its demonstrations as a Minari dataset named by the Gymnasium id, which
    Python reads back."""
    _cli("--threads", "1", "expert", "train", "--algo", "sac", "--env", PY_ENV,
         "--steps", "300", "--learning-starts", "100", "--eval-freq", "300",
         "--log-interval", "300", "--eval-episodes", "2", "--seed", "0",
         "--out", str(tmp_path / "expert"))
    policy = tmp_path / "expert" / "policy.safetensors"
    assert policy.is_file()
    # The expert's run directory records the env as a learner's does: id and kwargs.
    config = (tmp_path / "expert" / "config.toml").read_text()
    assert f'env = "{PY_ENV}"' in config and "env_kwargs = " in config, config
    _cli("demos", "collect", "--env", PY_ENV, "--expert", str(policy), "--episodes", "4",
         "--seed", "0", "--out", str(tmp_path / "demos"))
    demos = bco.Demonstrations.load(tmp_path / "demos")
    assert len(demos) == 4 and demos.is_labeled and demos.total_steps == 4 * 50
    assert demos.env_id == "point_mass:PointMass-v0"
    assert demos.dataset_id == "pointmass/expert-v0"
    # Minari's own reader takes it, and names the env as gymnasium.make does.
    from minari.dataset.minari_dataset import MinariDataset

    dataset = MinariDataset(str(tmp_path / "demos" / "data"))
    assert dataset.spec.env_spec.id == "point_mass:PointMass-v0"
    assert dataset.total_episodes == 4


@pytest.mark.parametrize("env_id", ["Layout-v0", "Layout64-v0"])
def test_observations_in_any_memory_layout_are_read_in_c_order(env_id, tmp_path):
    """A Fortran-ordered (2, 3) observation, float32 or float64: what bco records is
    ``numpy.ravel`` of it (C order), not its bytes in memory order."""
    out = tmp_path / "demos"
    _cli("demos", "collect", "--env", f"py:point_mass:{env_id}", "--expert", "random",
         "--episodes", "1", "--seed", "0", "--out", str(out))
    obs = np.asarray(bco.Demonstrations.load(out)[0].observations)
    want = np.stack([np.arange(6, dtype=np.float32) + t for t in range(6)])
    np.testing.assert_array_equal(obs.reshape(6, 6), want)


def test_the_cli_prints_the_traceback_of_an_exception_in_the_users_env(point_mass_dataset, tmp_path):
    demos = bco.Demonstrations.from_episodes(
        "ExplodingPointMass-v0", list(point_mass_dataset.iterate_episodes())
    ).save(tmp_path / "demos")
    env = {**os.environ, "PYTHONPATH": str(TESTS), "POINT_MASS_EXPLODE": "1"}
    done = subprocess.run(
        [bco_cli(), "--threads", "1", "train", "--algo", "bc", "--env",
         "py:point_mass:ExplodingPointMass-v0", "--demos", str(demos.path), "--labeled", "5",
         "--seed", "0", "--eval-episodes", "10", "--out", str(tmp_path / "run")],
        capture_output=True, text=True, timeout=300, env=env, cwd=TESTS,
    )
    assert done.returncode != 0, done.stderr
    err = done.stderr
    assert "Traceback (most recent call last)" in err, err
    assert "point_mass.py" in err and "in step" in err, err
    assert "RuntimeError: boom at episode 7" in err, err


class _Malformed(gym.Env):
    """A one-dimensional env whose step returns what Gymnasium's checker refuses: a flag
    that is not a bool, or a complex observation."""

    def __init__(self, flag=False, obs_dtype=np.float32):
        self.observation_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.action_space = gym.spaces.Discrete(2)
        self.flag, self.obs_dtype = flag, obs_dtype

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(1, np.float32), {}

    def step(self, action):
        return np.full(1, 0.5, self.obs_dtype), 1.0, self.flag, False, {}


@pytest.mark.parametrize("make, words", [
    (lambda: _Malformed(flag="no"), "returned terminated = 'no' (str): give a bool"),
    (lambda: _Malformed(flag=None), "returned terminated = None (NoneType): give a bool"),
    (lambda: _Malformed(obs_dtype=np.complex64), "has dtype dtype('complex64'): give real numbers"),
])
def test_a_malformed_step_is_refused_not_coerced(make, words):
    """A flag that is not a bool is not read as truthy, and a complex observation does not
    lose its imaginary part: each is an error naming what the env returned."""
    env_id = f"Malformed{abs(hash(words))}-v0"
    gym.register(env_id, entry_point=make, max_episode_steps=5)
    with pytest.raises(ValueError, match=re.escape(words)):
        bco.collect(env_id, "random", 1, seed=0)


def test_the_bco_command_exits_where_python_started_without_threading(tmp_path):
    """The package's `bco` command on a `py:` env ends, in an interpreter that did not import
    `threading` at start-up (a fresh virtual environment's; here `python -S`, which skips the
    site start-up that imports it). The env's Gymnasium imports `threading` on a worker
    thread, and Python waits at exit for the thread that first imported it, a worker that lives
    as long as the process: the command imports it on the main thread first."""
    import importlib.util
    import site

    assert importlib.util.find_spec("_bco_cli"), "the bco-rl package ships _bco_cli"
    paths = [str(TESTS), *site.getsitepackages(), site.getusersitepackages()]
    out = tmp_path / "demos"
    argv = ["bco", "--threads", "2", "demos", "collect", "--env", PY_ENV, "--expert", "random",
            "--episodes", "2", "--seed", "0", "--out", str(out)]
    code = (
        "import sys\n"
        f"sys.path[:0] = {paths!r}\n"
        "assert 'threading' not in sys.modules, 'threading imported at start-up'\n"
        "import _bco_cli\n"
        f"sys.argv = {argv!r}\n"
        "sys.exit(_bco_cli.main())\n"
    )
    try:
        done = subprocess.run(
            [sys.executable, "-S", "-c", code], capture_output=True, text=True, timeout=120,
            cwd=TESTS,
        )
    except subprocess.TimeoutExpired as e:
        pytest.fail(f"the bco command did not exit within 120 s: {e.stderr}")
    assert done.returncode == 0, done.stderr
    assert (out / "data" / "main_data.hdf5").is_file()


def test_a_call_returns_once_its_worker_thread_has_ended():
    """A Python call runs its work on a worker thread, which makes the user's env and so holds
    a Python thread state that it releases as the thread ends. The call returns only after: a
    script that exits at once would otherwise finalize the interpreter under that release and
    die of a segmentation fault (some runs in four, on a loaded machine). Counted in CPython's
    own list of thread states, in fresh interpreters, where the first call is the one that
    races: never more than the calling thread and the two workers of the rollouts' pool."""
    code = (
        "import ctypes, sys\n"
        "import bco, point_mass\n"
        "api = ctypes.pythonapi\n"
        "api.PyInterpreterState_Get.restype = ctypes.c_void_p\n"
        "api.PyInterpreterState_ThreadHead.restype = ctypes.c_void_p\n"
        "api.PyInterpreterState_ThreadHead.argtypes = [ctypes.c_void_p]\n"
        "api.PyThreadState_Next.restype = ctypes.c_void_p\n"
        "api.PyThreadState_Next.argtypes = [ctypes.c_void_p]\n"
        "def states():\n"
        "    n, state = 0, api.PyInterpreterState_ThreadHead(api.PyInterpreterState_Get())\n"
        "    while state:\n"
        "        n, state = n + 1, api.PyThreadState_Next(state)\n"
        "    return n\n"
        # This thread keeps the GIL after each call, as a script busy in Python would.
        "sys.setswitchinterval(1.0)\n"
        "counts = []\n"
        "for seed in range(3):\n"
        f"    bco.evaluate({PY_ENV!r}, 'random', episodes=2, seed=seed)\n"
        "    counts.append(states())\n"
        "print(counts)\n"
    )
    # Without `threads=`, the work runs on the worker thread itself, its rollouts on rayon's
    # global pool, here of two.
    env = {**os.environ, "RAYON_NUM_THREADS": "2"}
    for _ in range(4):
        done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                              timeout=120, cwd=TESTS, env=env)
        assert done.returncode == 0, done.stderr
        counts = json.loads(done.stdout.strip().splitlines()[-1])
        assert max(counts) <= 3, f"thread states after each call: {counts}"
