"""TensorBoard's event files of a run directory, read by TensorBoard's own EventAccumulator and
by tbparse: the curves equal progress.csv's values to the float32 bit, at the steps they say."""

import csv

import numpy as np
import pytest
from tbparse import SummaryReader
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

import bco
from conftest import run_cli

# BCO* on MountainCar from 1 labeled demonstration, small: a second or two.
TINY = {
    "bco_star": {
        "max_iterations": 2,
        "patience": 0,
        "rollouts_per_iteration": 5,
        "eval_episodes": 5,
        "policy_net": {"max_epochs": 30, "patience": 5},
        "inverse_net": {"max_epochs": 20, "patience": 5},
    },
    "normalization": {"episodes": 10},
}

LEARNER_TAGS = {
    "eval/normalized_reward": "normalized_reward",
    "eval/return_mean": "return_mean",
    "eval/return_std": "return_std",
    "inverse_model/label_accuracy": "label_accuracy",
    "inverse_model/samples": "inverse_samples",
    "inverse_model/epochs": "inverse_epochs",
    "inverse_model/val_loss": "inverse_val_loss",
    "policy/samples": "policy_samples",
    "policy/epochs": "policy_epochs",
    "policy/val_loss": "policy_val_loss",
    "time/iteration": "iteration",
    "time/eval_steps": "eval_steps",
}

EXPERT_TAGS = {
    "rollout/ep_rew_mean": "ep_return_mean",
    "rollout/ep_len_mean": "ep_length_mean",
    "rollout/exploration_rate": "exploration_rate",
    "eval/mean_reward": "eval_return_mean",
    "time/fps": "steps_per_second",
    "time/episodes": "episodes",
    "train/n_updates": "gradient_steps",
    "train/critic_loss": "critic_loss",
}


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _accumulated(tb):
    ea = EventAccumulator(str(tb), size_guidance={"scalars": 0})
    ea.Reload()
    return ea


def _bits(x):
    return np.float32(x).view(np.uint32)


def _expect_curves(ea, rows, tags):
    """Each tag's points: one per row that has its column, at the row's env steps, equal to
    the column's value as float32."""
    for tag, column in tags.items():
        want = [(int(r["env_steps"]), float(r[column])) for r in rows if r.get(column)]
        assert want, f"progress.csv has no {column}"
        got = [(e.step, e.value) for e in ea.Scalars(tag)]
        assert [s for s, _ in got] == [s for s, _ in want], tag
        for (_, g), (_, w) in zip(got, want):
            assert _bits(g) == _bits(w), (tag, g, w)


def _star(demos, out, **kw):
    return bco.train(
        "bco-star", "MountainCar-v0", demos, labeled=1, seed=0, out=out, expert="scripted",
        expert_epsilon=0.01, threads=1, config=TINY, verbose=0, **kw,
    )


def test_a_learners_curves_equal_its_progress_csv(mountaincar_demos, tmp_path):
    run = _star(mountaincar_demos, tmp_path / "run")
    rows = _rows(run.path / "progress.csv")
    ea = _accumulated(run.path / "tb")
    _expect_curves(ea, rows, LEARNER_TAGS)
    # Each fit's epochs, one curve over the run: steps 1, 2, ... as many as progress.csv counts.
    for net, column in [("policy", "policy_epochs"), ("inverse_model", "inverse_epochs")]:
        total = sum(int(r[column]) for r in rows)
        for curve in ("train_loss", "val_loss"):
            steps = [e.step for e in ea.Scalars(f"fit/{net}/{curve}")]
            assert steps == list(range(1, total + 1)), (net, curve)
    # tbparse reads the same file to the same values.
    df = SummaryReader(str(run.path / "tb")).scalars
    reward = df[df.tag == "eval/normalized_reward"]
    assert list(reward.step) == [int(r["env_steps"]) for r in rows]
    assert [_bits(v) for v in reward.value] == [_bits(float(r["normalized_reward"])) for r in rows]


def test_an_experts_curves_carry_stable_baselines3s_tags(tmp_path):
    out = tmp_path / "dqn"
    run_cli(
        "--threads", "1", "expert", "train", "--algo", "dqn", "--env", "CartPole-v1",
        "--steps", "3000", "--learning-starts", "500", "--log-interval", "500",
        "--eval-freq", "1500", "--eval-episodes", "3", "--checkpoint-freq", "1000",
        "--seed", "0", "--out", str(out),
    )
    rows = _rows(out / "progress.csv")
    assert len(rows) == 6
    _expect_curves(_accumulated(out / "tb"), rows, EXPERT_TAGS)


def test_tensorboard_off_writes_no_events_and_on_again_draws_the_committed_rows(
    mountaincar_demos, tmp_path
):
    run = _star(mountaincar_demos, tmp_path / "run", tensorboard=False)
    assert not (run.path / "tb").exists()
    assert "tensorboard = false" in (run.path / "config.toml").read_text()
    # The same run with TensorBoard on resumes (nothing to redo) and draws its committed rows;
    # the fits' epochs it did not record are not there.
    again = _star(mountaincar_demos, tmp_path / "run")
    rows = _rows(again.path / "progress.csv")
    ea = _accumulated(again.path / "tb")
    _expect_curves(ea, rows, LEARNER_TAGS)
    assert not any(t.startswith("fit/") for t in ea.Tags()["scalars"])


def test_the_cli_flag_turns_tensorboard_off(mountaincar_demos, tmp_path):
    out = tmp_path / "bc"
    run_cli(
        "--threads", "1", "train", "--algo", "bc", "--env", "MountainCar-v0", "--demos",
        str(mountaincar_demos), "--expert", "scripted", "--expert-epsilon", "0.01",
        "--eval-episodes", "3", "--out", str(out), "--no-tensorboard",
    )
    assert (out / "progress.csv").is_file() and not (out / "tb").exists()
    with pytest.raises(Exception):
        _accumulated(out / "tb").Scalars("eval/normalized_reward")


def test_bco_report_draws_the_curves_of_runs_without_them(mountaincar_demos, tmp_path):
    learner = _star(mountaincar_demos, tmp_path / "learner", tensorboard=False).path
    expert = tmp_path / "expert"
    run_cli(
        "--threads", "1", "expert", "train", "--algo", "dqn", "--env", "CartPole-v1",
        "--steps", "2000", "--learning-starts", "500", "--log-interval", "500",
        "--eval-freq", "1000", "--eval-episodes", "3", "--seed", "0", "--out", str(expert),
        "--no-tensorboard",
    )
    assert not (learner / "tb").exists() and not (expert / "tb").exists()
    out = run_cli("report", "--tensorboard", str(learner), str(expert)).stdout
    assert out.count("wrote ") == 2, out
    assert "bco-star" in out  # the table, of the learner's run
    _expect_curves(_accumulated(learner / "tb"), _rows(learner / "progress.csv"), LEARNER_TAGS)
    _expect_curves(_accumulated(expert / "tb"), _rows(expert / "progress.csv"), EXPERT_TAGS)
    again = run_cli("report", "--tensorboard", str(learner)).stdout
    assert "has its TensorBoard curves already" in again


def test_a_sweep_logs_each_runs_axes_for_the_hparams_tab(tmp_path):
    """Each run of a sweep records its resolved config (the sweep's axes at that run among its
    keys) as the HParams plugin's `SessionStartInfo`, read back with the plugin's own protobuf;
    its group (the runs the HParams tab averages) is its setting less the seed."""
    from tensorboard.plugins.hparams import plugin_data_pb2

    (tmp_path / "bc.toml").write_text(
        'algo = "bc"\nenv = "MountainCar-v0"\ndemos = "demos"\nlabeled = 1\nseed = 0\n'
        "[normalization]\nexpert = \"scripted\"\nepsilon = 0.01\nepisodes = 10\n"
        "[bc]\neval_episodes = 3\n[bc.policy_net]\nmax_epochs = 20\npatience = 5\n"
    )
    (tmp_path / "sweep.toml").write_text(
        f'root = "{tmp_path / "runs"}"\n'
        "[[input]]\nname = \"demos\"\n"
        'collect = { env = "MountainCar-v0", expert = "scripted", epsilon = 0.01, '
        "episodes = 4, seed = 0 }\n"
        "[axes]\nlabeled = [1, 2]\n"
        f'[[experiment]]\nname = "bc"\nconfig = "{tmp_path / "bc.toml"}"\ndemos = "demos"\n'
    )
    run_cli("--threads", "2", "sweep", "run", str(tmp_path / "sweep.toml"), "--jobs", "2")
    dirs = sorted((tmp_path / "runs" / "bc").iterdir())
    assert len(dirs) == 2, dirs
    seen = []
    for d in dirs:
        ea = _accumulated(d / "tb")
        content = ea.PluginTagToContent("hparams")["_hparams_/session_start_info"]
        data = plugin_data_pb2.HParamsPluginData.FromString(content)
        start = data.session_start_info
        labeled = start.hparams["labeled"].number_value
        assert start.group_name == f"bc, labeled={labeled:.0f}"
        assert start.hparams["algo"].string_value == "bc"
        assert start.hparams["env"].string_value == "MountainCar-v0"
        assert start.hparams["seed"].number_value == 0
        # Every key of the resolved config, by its dotted name.
        assert start.hparams["bc.policy_net.max_epochs"].number_value == 20
        assert start.hparams["normalization.expert"].string_value == "scripted"
        assert "threads" not in start.hparams and "tensorboard" not in start.hparams
        seen.append(labeled)
        # The run's curves are the plugin's metrics, in the same run (folder).
        assert "eval/normalized_reward" in ea.Tags()["scalars"]
    assert sorted(seen) == [1, 2]


def _free_port():
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_tensorboards_page_lists_a_runs_curves(mountaincar_demos, tmp_path):
    """`tensorboard --logdir RUN` on loopback, its page drawn by headless Chromium: the page's
    text lists each group of the run's tags with its count of charts, and the eval charts by
    name; a screenshot is taken too (a PNG of the page, its size checked)."""
    import os
    import re
    import shutil
    import subprocess
    import sys
    import time
    import urllib.request

    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        if os.environ.get("BCO_REQUIRE_INTEROP") == "1":
            pytest.fail("chromium is missing (BCO_REQUIRE_INTEROP=1): tools/setup.sh installs it")
        pytest.skip("no chromium (tools/setup.sh installs it)")
    run = _star(mountaincar_demos, tmp_path / "demo")
    port = _free_port()
    server = subprocess.Popen(
        [sys.executable, "-m", "tensorboard.main", "--logdir", str(run.path), "--host",
         "127.0.0.1", "--port", str(port)],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
    )
    try:
        url = f"http://127.0.0.1:{port}/"
        # Up, and the run's event files read (the scalars plugin's own list of tags).
        for _ in range(120):
            try:
                with urllib.request.urlopen(url + "data/plugin/scalars/tags", timeout=1) as r:
                    if b"eval/normalized_reward" in r.read():
                        break
            except OSError:
                pass
            time.sleep(0.5)
        else:
            pytest.fail("tensorboard did not list the run's tags within a minute")
        flags = [
            "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
            "--disable-background-networking", "--disable-component-update", "--disable-sync",
            f"--user-data-dir={tmp_path / 'chromium'}", "--virtual-time-budget=15000",
            "--window-size=1400,1000",
        ]
        page = subprocess.run(
            [chromium, *flags, "--dump-dom", url + "#timeseries"], capture_output=True,
            text=True, timeout=120,
        ).stdout
        shot = tmp_path / "tensorboard.png"
        subprocess.run([chromium, *flags, f"--screenshot={shot}", url + "#timeseries"],
                       capture_output=True, timeout=120)
        assert shot.is_file() and shot.stat().st_size > 10_000
    finally:
        server.terminate()
        server.wait(timeout=30)
    text = re.sub(r"\s+", " ", re.sub(r"<[^>]+>", " ", page))
    ea = _accumulated(run.path / "tb")
    groups = {}
    for tag in ea.Tags()["scalars"]:
        groups[tag.split("/")[0]] = groups.get(tag.split("/")[0], 0) + 1
    assert set(groups) == {"eval", "fit", "inverse_model", "policy", "time"}, groups
    for group, count in groups.items():
        assert f"{group} {count} card" in text, (group, count, text[:2000])
    # The first group's charts are drawn, each under its tag (the group name and the rest in
    # two elements of the title).
    for tag in ("eval/normalized_reward", "eval/return_mean", "eval/return_std"):
        assert tag.replace("/", " /") in text, tag
