"""Learners from Python: bco.train equals `bco train`, learns, resumes after Ctrl-C; policies;
errors."""

import _thread
import signal
import threading
import time

import gymnasium as gym
import numpy as np
import pytest

import bco
from conftest import run_cli

# BCO* from 1 labeled demonstration, small enough for CI (tests of crates/bco use the same).
STAR = {
    "bco_star": {
        "max_iterations": 2,
        "patience": 0,
        "eval_episodes": 50,
        "policy_net": {"max_epochs": 200, "patience": 15},
        "inverse_net": {"max_epochs": 60, "patience": 8},
    },
    "normalization": {"episodes": 100},
}


def star(demos, out, **kw):
    return bco.train(
        "bco-star", "MountainCar-v0", demos, labeled=1, seed=0, out=out,
        expert="scripted", expert_epsilon=0.01, threads=1, config=STAR, verbose=0, **kw,
    )


NUMBERS = ["iteration", "env_steps", "return_mean", "return_std", "normalized_reward", "label_accuracy"]


def _numbers(rows):
    return [[r.get(k) for k in NUMBERS] for r in rows]


def test_bco_star_from_python_learns_and_equals_the_cli(mountaincar_demos, tmp_path):
    run = star(bco.Demonstrations.load(mountaincar_demos), tmp_path / "py")
    rows = run.progress
    assert len(rows) == 3
    assert rows[-1]["normalized_reward"] >= 0.8, rows
    # The same experiment through the CLI: `bco run` of the config bco.train wrote.
    cli_config = tmp_path / "cli.toml"
    cli_config.write_text((run.path / "config.toml").read_text())
    run_cli("--threads", "1", "run", str(cli_config), "--out", str(tmp_path / "cli"))
    assert _numbers(bco.Run(tmp_path / "cli").progress) == _numbers(rows)
    # Run's views of the directory.
    assert run.config["algo"] == "bco-star" and run.config["bco_star"]["max_iterations"] == 2
    assert run.summary
    # The policy acts like an SB3 policy, on one observation or a batch.
    policy = run.policy
    obs, _ = gym.make("bco/MountainCar-v0").reset(seed=0)
    action, state = policy.predict(obs, deterministic=True)
    assert state is None and action.shape == () and 0 <= int(action) < 3
    batch, _ = policy.predict(np.stack([obs, obs, obs]), deterministic=True)
    assert batch.shape == (3,) and (batch == action).all()
    # Calling again resumes the finished run: nothing is redone, the numbers are the same.
    again = star(bco.Demonstrations.load(mountaincar_demos), tmp_path / "py")
    assert _numbers(again.progress) == _numbers(rows)


def test_train_on_cli_flags_equals_bco_train(mountaincar_demos, tmp_path):
    """`bco train` flags and bco.train keywords write the same config.toml."""
    _, _, text = bco._bco.train(
        "bc", "MountainCar-v0", str(mountaincar_demos), str(tmp_path / "x"), 2, 3, None,
        expert="scripted", expert_epsilon=0.01, eval_episodes=10, threads=1, dry_run=True,
    )
    cli = run_cli(
        "--threads", "1", "train", "--algo", "bc", "--env", "MountainCar-v0",
        "--demos", str(mountaincar_demos), "--labeled", "2", "--seed", "3",
        "--expert", "scripted", "--expert-epsilon", "0.01", "--eval-episodes", "10",
        "--out", str(tmp_path / "x"), "--dry-run",
    ).stdout
    assert text == cli


@pytest.fixture
def sigint_raises():
    """SIGINT raising KeyboardInterrupt, as in an interactive session, whatever the launcher
    left: a shell starts a background job (`cmd &`) with SIGINT ignored, and then Python keeps
    it ignored and `_thread.interrupt_main` does nothing."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


def test_keyboard_interrupt_leaves_a_run_that_resumes_to_the_same_numbers(
    mountaincar_demos, tmp_path, sigint_raises
):
    demos = bco.Demonstrations.load(mountaincar_demos)
    whole = star(demos, tmp_path / "whole")
    # Ctrl-C (SIGINT's KeyboardInterrupt in the main thread) once training is under way.
    timer = threading.Timer(2.0, _thread.interrupt_main)
    timer.start()
    started = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        star(demos, tmp_path / "cut")
        pytest.fail("training finished before the interrupt; make it longer")
    stopped = time.monotonic() - started
    timer.cancel()
    assert stopped < 2.0 + 1.5, f"took {stopped:.1f} s to stop"
    resumed = star(demos, tmp_path / "cut")
    assert _numbers(resumed.progress) == _numbers(whole.progress)


def test_keyboard_interrupt_stops_a_long_evaluation_within_a_second(sigint_raises):
    # 10^7 random-policy episodes would take minutes; Ctrl-C after half a second.
    timer = threading.Timer(0.5, _thread.interrupt_main)
    timer.start()
    started = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        bco.evaluate("CartPole-v1", "random", episodes=10_000_000, threads=1)
        pytest.fail("the evaluation finished before the interrupt; make it longer")
    stopped = time.monotonic() - started
    timer.cancel()
    assert stopped < 0.5 + 1.0, f"took {stopped:.1f} s to stop"
    # Past the bound: refused before any episode.
    with pytest.raises(ValueError, match="limit of 100000000"):
        bco.evaluate("CartPole-v1", "random", episodes=10**12)


def test_bco_stars_semi_supervised_inverse_model_from_python(mountaincar_demos, tmp_path):
    """[bco_star.semi_supervised] as a config dict, both options: pseudo-labels join from
    iteration 1, the consistency loss is reported from iteration 0, both in progress.csv, and a
    bad value or an unknown key is refused naming it."""
    semi = {"semi_supervised": {
        "pseudo_labels": {"confidence": 0.95, "members": 3, "max_spread": 0.1},
        "consistency": {"weight": 1.0, "noise": 0.1, "perturb": "state"},
    }}
    config = {**STAR, "bco_star": {**STAR["bco_star"], **semi}}
    run = bco.train(
        "bco-star", "MountainCar-v0", mountaincar_demos, labeled=1, seed=0, out=tmp_path / "ss",
        expert="scripted", expert_epsilon=0.01, threads=1, config=config, verbose=0,
    )
    rows = run.progress
    assert rows[0]["pseudo_labels"] is None and rows[1]["pseudo_labels"] > 1000, rows
    assert rows[1]["pseudo_label_accuracy"] > 0.97 and rows[-1]["normalized_reward"] >= 0.8, rows
    assert all(0 <= r["consistency_loss"] < 1 for r in rows), rows
    assert run.config["bco_star"]["semi_supervised"] == semi["semi_supervised"]
    bad = {**STAR, "bco_star": {**STAR["bco_star"], "semi_supervised": {"pseudo_labels": {
        "confidence": 1.5}}}}
    with pytest.raises(ValueError, match=r"confidence 1.5 is no probability: give one in \(0, 1\]"):
        bco.train("bco-star", "MountainCar-v0", mountaincar_demos, out=tmp_path / "bad",
                  verbose=0, config=bad)
    unknown = {"bco_star": {"semi_supervised": {"mixmatch": {}}}}
    with pytest.raises(KeyError, match="semi_supervised.mixmatch"):
        bco.train("bco-star", "MountainCar-v0", mountaincar_demos, out=tmp_path / "unknown",
                  verbose=0, config=unknown)


def test_errors_are_python_exceptions(mountaincar_demos, tmp_path):
    demos = bco.Demonstrations.load(mountaincar_demos)
    with pytest.raises(ValueError, match="Nope-v0"):
        bco.train("bc", "Nope-v0", demos, out=tmp_path / "a", verbose=0)
    with pytest.raises(ValueError, match="unknown algorithm"):
        bco.train("bcq", "MountainCar-v0", demos, out=tmp_path / "b", verbose=0)
    with pytest.raises(ValueError, match="CartPole-v1"):
        bco.train("bc", "CartPole-v1", demos, out=tmp_path / "c", verbose=0)
    with pytest.raises(KeyError, match="learning_rat") as e:
        bco.train("bc", "MountainCar-v0", demos, out=tmp_path / "d", verbose=0,
                  config={"bc": {"learning_rat": 0.1}})
    # Said of the caller's own key, not of a line of the TOML bco merged it into.
    message = str(e.value)
    assert message.startswith(
        "'config key `bc.learning_rat` is not a key of bc: expected `eval_episodes` or "
        "`policy_net`"), message
    assert "line" not in message and "\\n" not in message, message
    with pytest.raises(KeyError, match="config key `bco_star.policy_net.max_epoch` is not a key "
                       "of bco_star.policy_net: expected one of"):
        bco.train("bco-star", "MountainCar-v0", demos, out=tmp_path / "f", verbose=0,
                  config={"bco_star": {"policy_net": {"max_epoch": 3}}})
    with pytest.raises(KeyError, match="bco_star"):
        bco.train("bc", "MountainCar-v0", demos, out=tmp_path / "e", verbose=0,
                  config={"bco_star": {"max_iterations": 3}})
    with pytest.raises(FileNotFoundError):
        bco.train("bc", "MountainCar-v0", tmp_path / "no-demos", out=tmp_path / "f", verbose=0)
    with pytest.raises(FileNotFoundError):
        bco.Policy.load(tmp_path / "no-policy.safetensors")
    with pytest.raises(ValueError, match="max-iterations"):
        bco.train("bc", "MountainCar-v0", demos, out=tmp_path / "g", verbose=0, max_iterations=3)


def test_keywords_and_config_that_disagree_and_bad_values_are_refused(mountaincar_demos, tmp_path):
    """A keyword and `config` that set the same thing must agree; a bad value or type is a
    ValueError, another learner's section a KeyError, and nothing is written before."""
    demos = bco.Demonstrations.load(mountaincar_demos)

    def train(out, **kw):
        return bco.train("bco-star", "MountainCar-v0", demos, out=tmp_path / out, verbose=0, **kw)

    with pytest.raises(ValueError, match=r"max_iterations=3 and config's max_iterations = 1 disagree"):
        train("a", max_iterations=3, config={"bco_star": {"max_iterations": 1}})
    with pytest.raises(ValueError, match=r"eval_episodes=0 and config's eval_episodes = 5"):
        train("b", eval_episodes=0, config={"bco_star": {"eval_episodes": 5}})
    with pytest.raises(ValueError, match="threads=Some\\(2\\) and config's threads = Some\\(1\\)"):
        train("c", threads=2, config={"threads": 1})
    with pytest.raises(ValueError, match="invalid type"):
        train("d", config={"bco_star": {"eval_episodes": "3"}})
    with pytest.raises(KeyError, match=r"\[bc\] section"):
        train("e", config={"bc": {"eval_episodes": 500}})
    for threads in (0, 100_000):
        with pytest.raises(ValueError, match="from 1 to 1024"):
            train("f", threads=threads)
    with pytest.raises(ValueError, match="batch_size = 1099511627776"):
        train("g", config={"bco_star": {"policy_net": {"batch_size": 2**40}}})
    with pytest.raises(ValueError, match=r"config key bco_star.policy_net.learning_rate = nan: "
                       "give a finite number"):
        train("j", config={"bco_star": {"policy_net": {"learning_rate": float("nan")}}})
    with pytest.raises(ValueError, match="largest integer a TOML config holds"):
        train("i", seed=2**64 - 1)
    # Equal values are no conflict.
    with pytest.raises(ValueError, match="max_epochs = 1099511627776 is past 1000000"):
        train("h", max_iterations=1, config={"bco_star": {"max_iterations": 1,
                                                          "inverse_net": {"max_epochs": 2**40}}})
    assert not any((tmp_path / n).exists() for n in "abcdefghij")
