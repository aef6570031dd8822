"""Datasets: bco's Minari files in Minari, Minari's in bco, NumPy episodes, errors."""

import json

import gymnasium as gym
import numpy as np
import pytest

import bco

minari = pytest.importorskip("minari")


def test_a_bco_dataset_loads_in_minari_and_back(mountaincar_demos, tmp_path):
    demos = bco.Demonstrations.load(mountaincar_demos)
    assert len(demos) == 30 and demos.env_id == "MountainCar-v0" and demos.is_labeled
    # Minari opens a dataset's data folder by path.
    theirs = minari.MinariDataset(str(mountaincar_demos / "data"))
    assert theirs.total_episodes == 30
    for ours, ep in zip(demos, theirs.iterate_episodes()):
        np.testing.assert_array_equal(ours.observations, ep.observations)
        np.testing.assert_array_equal(ours.actions, ep.actions)
        np.testing.assert_array_equal(ours.rewards, ep.rewards)
    again = bco.Demonstrations.from_minari(theirs)
    assert len(again) == 30 and again.env_id == "MountainCar-v0"
    np.testing.assert_array_equal(again.returns, demos.returns)


def test_from_episodes_builds_observation_only_demonstrations(tmp_path):
    env = gym.make("MountainCar-v0")
    episodes = []
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        rows = [obs]
        for _ in range(40):
            obs, *_ = env.step(2 if obs[1] >= 0 else 0)
            rows.append(obs)
        episodes.append({"observations": np.stack(rows)})
    demos = bco.Demonstrations.from_episodes("bco/MountainCar-v0", episodes)
    assert len(demos) == 3 and not demos.is_labeled and demos.total_steps == 120
    assert demos[0].actions is None and demos[0].truncations[-1]
    saved = demos.save(tmp_path / "logs")
    back = bco.Demonstrations.load(saved.path)
    np.testing.assert_array_equal(back[2].observations, episodes[2]["observations"])
    # What Demonstrations.save writes is a Minari dataset too.
    theirs = minari.MinariDataset(str(saved.path / "data"))
    assert theirs.total_episodes == 3 and theirs.total_steps == 120
    first = next(iter(theirs.iterate_episodes()))
    np.testing.assert_array_equal(first.observations, episodes[0]["observations"])


def test_from_episodes_names_what_is_wrong():
    with pytest.raises(ValueError, match="episode 0: observations have 3 columns"):
        bco.Demonstrations.from_episodes("MountainCar-v0", [{"observations": np.zeros((5, 3))}])
    with pytest.raises(ValueError, match="4 actions for 6 observations"):
        bco.Demonstrations.from_episodes(
            "MountainCar-v0",
            [{"observations": np.zeros((6, 2)), "actions": np.zeros(4, dtype=np.int64)}],
        )
    with pytest.raises(ValueError, match="outside Discrete"):
        bco.Demonstrations.from_episodes(
            "MountainCar-v0",
            [{"observations": np.zeros((3, 2)), "actions": np.array([0, 7])}],
        )


def test_a_missing_dataset_is_file_not_found(tmp_path):
    with pytest.raises(FileNotFoundError):
        bco.Demonstrations.load(tmp_path / "nothing-here")


def test_minari_data_collector_dataset_trains_bco_star(tmp_path, monkeypatch):
    """A dataset written by Minari's own DataCollector (scripted expert through Gymnasium),
    converted with from_minari, trains BCO* from Python."""
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    env = minari.DataCollector(gym.make("MountainCar-v0"))
    rng = np.random.default_rng(0)
    for ep in range(12):
        obs, _ = env.reset(seed=ep)
        done = False
        while not done:
            push = 2 if obs[1] >= 0 else 0
            action = push if rng.random() >= 0.01 else int(rng.choice([a for a in range(3) if a != push]))
            obs, _, term, trunc, _ = env.step(action)
            done = term or trunc
    dataset = env.create_dataset(dataset_id="mountaincar/collector-v0", algorithm_name="scripted")
    demos = bco.Demonstrations.from_minari(dataset)
    assert len(demos) == 12 and demos.is_labeled
    run = bco.train(
        "bco-star", "MountainCar-v0", demos, labeled=1, seed=0, out=tmp_path / "run",
        expert="scripted", expert_epsilon=0.01, eval_episodes=20, verbose=0,
        config={"bco_star": {"max_iterations": 1, "patience": 0,
                             "policy_net": {"max_epochs": 100, "patience": 10},
                             "inverse_net": {"max_epochs": 40, "patience": 8}},
                "normalization": {"episodes": 100}},
    )
    rows = run.progress
    assert [r["iteration"] for r in rows] == [0, 1]
    assert rows[-1]["label_accuracy"] > 0.8


def test_collect_records_what_the_cli_records(mountaincar_demos, tmp_path):
    """bco.collect with the CLI's arguments gives its dataset, episode for episode, and on
    any thread count; `out` writes it as a Minari folder and refuses to replace one."""
    cli = bco.Demonstrations.load(mountaincar_demos)
    ours = bco.collect("MountainCar-v0", "scripted", 30, seed=0, epsilon=0.01, threads=1)
    assert len(ours) == 30 and ours.is_labeled and ours.path is None
    assert ours.dataset_id == cli.dataset_id == "mountaincar/scripted-v0"
    for a, b in zip(ours, cli):
        np.testing.assert_array_equal(a.observations, b.observations)
        np.testing.assert_array_equal(a.actions, b.actions)
    two = bco.collect("bco/MountainCar-v0", "scripted", 30, epsilon=0.01, threads=2,
                      out=tmp_path / "mc", dataset_id="mountaincar/mine-v0")
    assert two.path == tmp_path / "mc" and two.dataset_id == "mountaincar/mine-v0"
    np.testing.assert_array_equal(two.returns, cli.returns)
    theirs = minari.MinariDataset(str(tmp_path / "mc" / "data"))
    assert theirs.total_episodes == 30
    with pytest.raises(FileExistsError, match="force=True"):
        bco.collect("MountainCar-v0", "random", 2, out=tmp_path / "mc")
    again = bco.collect("MountainCar-v0", "random", 2, out=tmp_path / "mc", force=True)
    assert len(bco.Demonstrations.load(again.path)) == 2


def test_collect_from_a_policy_file_as_an_epsilon_expert():
    """A trained expert's file, with Gaussian noise of the paper's variance."""
    from conftest import ROOT

    expert = ROOT / "experts" / "pendulum-v1-sac" / "policy.safetensors"
    clean = bco.collect("Pendulum-v1", expert, 2, seed=3)
    noisy = bco.collect("Pendulum-v1", expert, 2, seed=3, noise_variance=0.04)
    assert clean.dataset_id == "pendulum/expert-v0" and len(noisy) == 2
    assert noisy[0].actions.shape == clean[0].actions.shape == (200, 1)
    assert not np.array_equal(noisy[0].actions, clean[0].actions)


def test_collect_names_what_is_wrong(tmp_path):
    with pytest.raises(ValueError, match="episodes must be at least 1"):
        bco.collect("MountainCar-v0", "scripted", 0)
    with pytest.raises(ValueError, match="not both"):
        bco.collect("MountainCar-v0", "scripted", 2, epsilon=0.1, noise_variance=0.04)
    with pytest.raises(ValueError, match="neither `random`, `scripted` nor an existing policy"):
        bco.collect("MountainCar-v0", str(tmp_path / "missing.safetensors"), 2)
    with pytest.raises(ValueError, match="scripted"):
        bco.collect("CartPole-v1", "scripted", 2)
    with pytest.raises(TypeError, match="dataset_id must be a str or None, not int"):
        bco.collect("MountainCar-v0", "random", 2, dataset_id=5)
    with pytest.raises(ValueError, match=r"epsilon must lie in \[0, 1\], got 5e-324|got -5e-324"):
        bco.collect("MountainCar-v0", "random", 2, epsilon=-5e-324)


def _collector_dataset(env_id, dataset_id, episodes=2, seed=0):
    """A dataset of a seeded random policy recorded by Minari's own DataCollector on
    Gymnasium's env, as anyone records one (MuJoCo: float64 observations)."""
    env = minari.DataCollector(gym.make(env_id))
    env.action_space.seed(seed)
    for ep in range(episodes):
        env.reset(seed=seed + ep)
        done = False
        while not done:
            _, _, term, trunc, _ = env.step(env.action_space.sample())
            done = term or trunc
    dataset = env.create_dataset(dataset_id=dataset_id, algorithm_name="random")
    env.close()
    return dataset


@pytest.mark.parametrize("env_id", ["Reacher-v5", "InvertedPendulum-v5"])
def test_minari_float64_datasets_load_through_every_path(env_id, tmp_path, monkeypatch):
    """A DataCollector dataset of a Gymnasium MuJoCo env loads by path (bco demos info,
    Demonstrations.load, bco train --demos), keeps its float64 observations, and saves back
    as float64 under a new id, which Minari reads as the env's dtype and recovers the env of."""
    from conftest import run_cli

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    name = env_id.split("-")[0].lower()
    source = _collector_dataset(env_id, f"{name}/random-v0")
    folder = tmp_path / "minari" / name / "random-v0"
    gym_space = gym.make(env_id).observation_space
    assert gym_space.dtype == np.float64

    info = json.loads(run_cli("demos", "info", "--json", str(folder)).stdout)
    assert info["episodes"] == 2 and info["steps"] == source.total_steps
    assert info["observation_dtype"] == "float64" and info["env_id"] == env_id
    assert "float64" in run_cli("demos", "info", str(folder)).stdout

    demos = bco.Demonstrations.load(folder)
    assert demos.observation_dtype == np.float64 and demos.dataset_id == f"{name}/random-v0"
    for ours, theirs in zip(demos, source.iterate_episodes()):
        assert ours.observations.dtype == np.float64
        np.testing.assert_array_equal(ours.observations, theirs.observations)
        np.testing.assert_array_equal(ours.actions, theirs.actions)
        np.testing.assert_array_equal(ours.rewards, theirs.rewards)
    assert bco.Demonstrations.from_minari(source).observation_dtype == np.float64

    saved = demos.head(1).save(tmp_path / "copy")
    assert saved.dataset_id == f"bco/{name}-v0" and saved.observation_dtype == np.float64
    back = minari.MinariDataset(str(tmp_path / "copy" / "data"))
    assert back.id == f"bco/{name}-v0" and back.total_episodes == 1
    assert back.observation_space == gym_space and back.observation_space.dtype == np.float64
    np.testing.assert_array_equal(
        next(iter(back.iterate_episodes())).observations, demos[0].observations
    )
    back.recover_environment().close()
    assert demos.save(tmp_path / "named", dataset_id=f"{name}/mine-v1").dataset_id == (
        f"{name}/mine-v1"
    )

    # `bco demos convert` keeps the dtype too, under a new id.
    run_cli("demos", "convert", str(folder), str(tmp_path / "converted"))
    converted = minari.MinariDataset(str(tmp_path / "converted" / "data"))
    assert converted.id == f"bco/{name}-v0" and converted.observation_space == gym_space
    np.testing.assert_array_equal(
        next(iter(converted.iterate_episodes())).observations, demos[0].observations
    )

    # The CLI trains on it, the learner taking the observations as float32.
    run_cli(
        "--threads", "1", "train", "--algo", "bc", "--env", f"py:{env_id}", "--demos",
        str(folder), "--labeled", "2", "--seed", "0", "--out", str(tmp_path / "run"),
        "--eval-episodes", "2",
    )
    assert (tmp_path / "run" / "summary.json").is_file()
