"""SB3 trains on bco.sb3's Rust-stepped VecEnv exactly as on SB3's own make_vec_env over
bco's single env: the same seed gives the same weights, bit for bit, for PPO (CartPole-v1,
episodes that terminate) and SAC (Pendulum-v1, episodes that are truncated, which SAC
bootstraps through). bco's envs are Gymnasium's dynamics (test_envs.py) with their own
random starts; whether learning on them matches learning on Gymnasium's envs over seeds is
measured by `tools/bench_sb3.py --curves` (docs/benchmarks.md).

Each training runs in a fresh interpreter: torch's first optimizer imports Triton, whose LLVM
crashes a process that holds Mesa's (OSMesa, loaded by the render tests before this file)."""

import json
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("torch")


def _compare(algo, env_id, n_envs, steps, hyper):
    """Train on both VecEnvs with one seed and assert the same weights and episodes."""
    import numpy as np
    import torch
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.env_util import make_vec_env

    import bco.sb3

    # One thread, so that both runs' float sums are taken in the same order.
    torch.set_num_threads(1)
    cls = PPO if algo == "ppo" else SAC

    def train(venv):
        torch.manual_seed(0)
        model = cls("MlpPolicy", venv, seed=3, device="cpu", verbose=0, **hyper)
        initial = {k: v.clone() for k, v in model.policy.state_dict().items()}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            model.learn(total_timesteps=steps)
        venv.close()
        return initial, model

    ours = bco.sb3.make_vec_env(f"bco/{env_id}", n_envs=n_envs, num_threads=2, seed=3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        theirs = make_vec_env(f"bco/{env_id}", n_envs=n_envs, seed=3)
    initial, model_a = train(ours)
    _, model_b = train(theirs)
    a, b = model_a.policy.state_dict(), model_b.policy.state_dict()
    assert model_a.num_timesteps == model_b.num_timesteps >= steps
    assert list(a) == list(b)
    differ = [k for k in a if not torch.equal(a[k], b[k])]
    assert not differ, f"weights differ: {differ}"
    # It learned: the weights moved.
    assert any(not torch.equal(initial[k], a[k]) for k in a)
    # Both saw the same episodes, some of which ended (VecMonitor sums float32 rewards,
    # Monitor Python floats rounded to 6 decimals).
    returns = [[e["r"] for e in m.ep_info_buffer] for m in (model_a, model_b)]
    assert len(returns[0]) == len(returns[1]) >= 1
    np.testing.assert_allclose(returns[0], returns[1], rtol=1e-5)


_CHILD = (
    "import json, sys; sys.path.insert(0, sys.argv[1]); "
    "from test_sb3_training import _compare; _compare(**json.loads(sys.argv[2]))"
)


@pytest.mark.parametrize(
    "algo,env_id,n_envs,steps,hyper",
    [
        # rl-zoo's CartPole-v1 preset (its linear schedules at their start values).
        ("ppo", "CartPole-v1", 8, 1024,
         dict(n_steps=32, batch_size=256, gae_lambda=0.8, gamma=0.98, n_epochs=20,
              ent_coef=0.0, learning_rate=1e-3)),
        # 150 random steps, then a gradient step per env step, past a 200-step time limit.
        ("sac", "Pendulum-v1", 1, 230, dict(learning_starts=150, learning_rate=1e-3)),
    ],
)
def test_sb3_learns_the_same_weights_as_on_dummy_vec_env(algo, env_id, n_envs, steps, hyper):
    args = dict(algo=algo, env_id=env_id, n_envs=n_envs, steps=steps, hyper=hyper)
    out = subprocess.run(
        [sys.executable, "-c", _CHILD, str(Path(__file__).parent), json.dumps(args)],
        capture_output=True, text=True, timeout=300,
    )
    assert out.returncode == 0, out.stderr[-3000:]
