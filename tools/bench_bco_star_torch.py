#!/usr/bin/env python3
"""PyTorch + Gymnasium counterpart of `bco run configs/mountaincar-bench.toml --threads 1`.

The same BCO* work (Robertson & Walter 2020, Algorithm 1) as bco's run of that config, written
the straightforward way, on one CPU thread:
  * MountainCar-v0 (Gymnasium's `gym.make`), the same 30 demonstrations (bco's dataset converted
    to .npz: `bco demos convert DIR demos.npz`), the first 2 keep their actions (D0), the other
    28 are observation-only (D_demo; their true actions only measure the label accuracy);
  * iterations 0 to 4: fit the inverse dynamics model on D = D0 + every rollout so far (input
    `s_t, s_{t+1} - s_t`, softmax over the 3 actions, from scratch each time), label D_demo with
    it, fit the policy (iteration 0: BC on D0 alone; then D0 + the labeled D_demo), evaluate it
    greedily on 100 episodes, then (except after the last iteration) append 25 greedy rollouts
    to D;
  * every fit: MLP 300-200 ReLU (PyTorch's default init), inputs standardized with the
    training split's mean and population std (a std under 1e-6 taken as 1), 30% of the
    samples held out at random for validation, Adam (lr 1e-3) on shuffled minibatches of 128
    for exactly 50 epochs, the validation loss (mean cross-entropy) after each epoch, the
    weights of the lowest one kept (the initial weights count as epoch 0).

Usage: python3 tools/bench_bco_star_torch.py --demos runs/bench-iteration/demos.npz [--seed 0]
Prints one line per iteration (phase times, samples, return, label accuracy) and a JSON
summary with the total wall time (`seconds`), which tools/bench_iteration.sh compares.
"""

import argparse
import copy
import json
import time

import gymnasium as gym
import numpy as np
import torch
from torch import nn

EPOCHS = 50
BATCH = 128
VALIDATION = 0.3
ROLLOUTS = 25
EVAL_EPISODES = 100
ITERATIONS = 5  # 0 to 4
LABELED = 2


def load_episodes(path):
    """The .npz's episodes as (observations incl. the final one, actions) pairs."""
    d = np.load(path)
    obs, actions, starts = d["obs"], d["actions"][:, 0], d["episode_starts"]
    final = d["bco_final_obs"]
    bounds = list(np.flatnonzero(starts)) + [len(starts)]
    episodes = []
    for k, (a, b) in enumerate(zip(bounds[:-1], bounds[1:])):
        o = np.concatenate([obs[a:b], final[k : k + 1]]).astype(np.float32)
        episodes.append((o, actions[a:b].astype(np.int64)))
    return episodes


def mlp(in_dim, out_dim, hidden=(300, 200)):
    layers, d = [], in_dim
    for h in hidden:
        layers += [nn.Linear(d, h), nn.ReLU()]
        d = h
    layers.append(nn.Linear(d, out_dim))
    return nn.Sequential(*layers)


class Model:
    """A fitted classifier: standardizer and network."""

    def __init__(self, net, mean, std):
        self.net, self.mean, self.std = net, mean, std

    def predict(self, x):
        with torch.no_grad():
            z = (torch.as_tensor(x, dtype=torch.float32) - self.mean) / self.std
            return self.net(z).argmax(dim=-1)


def fit(x, y, n_out, rng):
    """The fit described in the module docstring; returns (Model, samples)."""
    n = len(x)
    order = rng.permutation(n)
    n_val = min(round(n * VALIDATION), n - 1) if n >= 10 else 0
    val_idx, train_idx = order[:n_val], order[n_val:]
    mean = x[train_idx].mean(axis=0)
    std = x[train_idx].std(axis=0)
    std = np.where(std >= 1e-6, std, 1.0)
    mean_t = torch.as_tensor(mean, dtype=torch.float32)
    std_t = torch.as_tensor(std, dtype=torch.float32)
    xs = (torch.as_tensor(x) - mean_t) / std_t
    ys = torch.as_tensor(y)
    net = mlp(x.shape[1], n_out)
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    loss_fn = nn.CrossEntropyLoss()
    xv, yv = xs[val_idx], ys[val_idx]

    def val_loss():
        with torch.no_grad():
            return loss_fn(net(xv), yv).item()

    best = val_loss() if n_val else None
    best_state = copy.deepcopy(net.state_dict())
    train_idx = torch.as_tensor(train_idx)
    for _ in range(EPOCHS):
        perm = train_idx[torch.randperm(len(train_idx))]
        for k in range(0, len(perm), BATCH):
            b = perm[k : k + BATCH]
            opt.zero_grad(set_to_none=True)
            loss = loss_fn(net(xs[b]), ys[b])
            loss.backward()
            opt.step()
        if n_val:
            v = val_loss()
            if v < best:
                best = v
                best_state = copy.deepcopy(net.state_dict())
    if n_val:
        net.load_state_dict(best_state)
    net.eval()
    return Model(net, mean_t, std_t)


def inverse_data(episodes):
    x = np.concatenate([np.concatenate([o[:-1], o[1:] - o[:-1]], axis=1) for o, _ in episodes])
    y = np.concatenate([a for _, a in episodes])
    return x, y


def policy_data(episodes):
    x = np.concatenate([o[:-1] for o, _ in episodes])
    y = np.concatenate([a for _, a in episodes])
    return x, y


def run_episodes(env, model, n, seed):
    """n greedy episodes of the policy; each one's observations (with the final one) and
    actions, and its return."""
    out = []
    for k in range(n):
        obs, _ = env.reset(seed=seed + k)
        o, a, ret = [obs], [], 0.0
        while True:
            with torch.no_grad():
                z = (torch.as_tensor(obs, dtype=torch.float32) - model.mean) / model.std
                act = int(model.net(z).argmax())
            obs, r, term, trunc, _ = env.step(act)
            o.append(obs)
            a.append(act)
            ret += r
            if term or trunc:
                break
        out.append(((np.array(o, dtype=np.float32), np.array(a, dtype=np.int64)), ret))
    return out


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--demos", required=True, help="bco's demonstrations as .npz")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1)
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed)
    rng = np.random.default_rng(a.seed)
    episodes = load_episodes(a.demos)
    d0, demo = episodes[:LABELED], episodes[LABELED:]
    demo_x, demo_truth = inverse_data(demo)
    lengths = [len(act) for _, act in demo]
    env = gym.make("MountainCar-v0")
    interactions = []
    rows = []
    # PyTorch's one-time start-up (its first backward pass and Adam step: about 3 s here) is
    # paid before the clock starts, on a fit whose result is thrown away (its own generator,
    # so the timed run draws what it would without it).
    fit(*inverse_data(d0), 3, np.random.default_rng(a.seed + 1))
    start = time.perf_counter()
    for i in range(ITERATIONS):
        t0 = time.perf_counter()
        x, y = inverse_data(d0 + interactions)
        inverse = fit(x, y, 3, rng)
        t1 = time.perf_counter()
        labels = inverse.predict(demo_x).numpy()
        accuracy = float((labels == demo_truth).mean())
        cut = np.cumsum(lengths)[:-1]
        labeled = [(o, lab) for (o, _), lab in zip(demo, np.split(labels, cut))]
        t2 = time.perf_counter()
        px, py = policy_data(d0 if i == 0 else d0 + labeled)
        policy = fit(px, py, 3, rng)
        t3 = time.perf_counter()
        evals = run_episodes(env, policy, EVAL_EPISODES, 1_000_000)
        ret = float(np.mean([r for _, r in evals]))
        t4 = time.perf_counter()
        if i + 1 < ITERATIONS:
            interactions += [e for e, _ in run_episodes(env, policy, ROLLOUTS, 10_000 * (i + 1))]
        t5 = time.perf_counter()
        row = {"iteration": i, "inverse_samples": len(x), "policy_samples": len(px),
               "return": ret, "label_accuracy": accuracy, "inverse_fit": t1 - t0,
               "label": t2 - t1, "policy_fit": t3 - t2, "evaluation": t4 - t3,
               "rollouts": t5 - t4, "seconds": t5 - t0}
        rows.append(row)
        print(f"iter {i}: {row['seconds']:.2f} s (inverse fit {row['inverse_fit']:.2f} on "
              f"{len(x)}, label {row['label']:.3f}, policy fit {row['policy_fit']:.2f} on "
              f"{len(px)}, eval {row['evaluation']:.2f}, rollouts {row['rollouts']:.2f}); "
              f"return {ret:.1f}, label accuracy {accuracy:.3f}", flush=True)
    total = time.perf_counter() - start
    print(json.dumps({"torch": torch.__version__, "gymnasium": gym.__version__,
                      "threads": a.threads, "seconds": total, "iterations": rows}))


if __name__ == "__main__":
    main()
