#!/usr/bin/env python3
"""PyTorch counterpart of `cargo bench -p bco --bench nn`, on one CPU thread.

Measures, for the paper's MLP (ReLU hidden layers 300-200) on
  * 2-300-200-3  (MountainCar policy: softmax classifier, cross-entropy) and
  * 54-300-200-8 (Ant-sized inverse dynamics model: regressor, MSE),
Adam steps per second at batch 128 (Adam lr 1e-3, PyTorch defaults otherwise, as the Rust
side) and batch-1 forward + argmax/clip latency ("predict_one").

Usage: python3 tools/bench_torch.py [--steps 2000] [--calls 20000] [--threads 1]
Needs only torch (and numpy through it); prints one line per measurement and a JSON summary.
"""

import argparse
import json
import time

import torch
from torch import nn

BATCH = 128


def mlp(in_dim, out_dim, hidden=(300, 200)):
    layers, d = [], in_dim
    for h in hidden:
        layers += [nn.Linear(d, h), nn.ReLU()]
        d = h
    layers.append(nn.Linear(d, out_dim))
    return nn.Sequential(*layers)


def bench_case(name, in_dim, out_dim, discrete, steps, calls):
    g = torch.Generator().manual_seed(0)
    n = BATCH * 20
    x = torch.rand(n, in_dim, generator=g) * 2 - 1
    if discrete:
        y = torch.randint(0, out_dim, (n,), generator=g)
        loss_fn = nn.CrossEntropyLoss()
    else:
        y = torch.rand(n, out_dim, generator=g) * 2 - 1
        loss_fn = nn.MSELoss()
    net = mlp(in_dim, out_dim)
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)

    def step(i):
        idx = torch.randint(0, n, (BATCH,), generator=g)
        opt.zero_grad(set_to_none=True)
        loss = loss_fn(net(x[idx]), y[idx])
        loss.backward()
        opt.step()
        return loss

    for i in range(min(100, steps)):  # warm-up
        step(i)
    t = time.perf_counter()
    for i in range(steps):
        step(i)
    steps_per_s = steps / (time.perf_counter() - t)

    low, high = -torch.ones(out_dim), torch.ones(out_dim)
    rows = [x[i].tolist() for i in range(256)]
    net.eval()

    def predict_one(obs):
        with torch.no_grad():
            out = net(torch.tensor(obs, dtype=torch.float32))
        if discrete:
            return int(out.argmax())
        return torch.clamp(out, low, high).tolist()

    for i in range(min(1000, calls)):
        predict_one(rows[i % len(rows)])
    t = time.perf_counter()
    for i in range(calls):
        predict_one(rows[i % len(rows)])
    latency_us = (time.perf_counter() - t) / calls * 1e6

    # The bare forward (tensor already built), for reference.
    xt = x[:1].clone()
    with torch.no_grad():
        t = time.perf_counter()
        for _ in range(calls):
            net(xt)
        forward_us = (time.perf_counter() - t) / calls * 1e6

    print(f"{name}: Adam batch {BATCH}: {steps_per_s:.0f} steps/s; "
          f"predict_one: {latency_us:.1f} us (bare forward {forward_us:.1f} us)")
    return {"net": name, "adam_steps_per_s": steps_per_s,
            "predict_one_us": latency_us, "forward_us": forward_us}


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--calls", type=int, default=20000)
    p.add_argument("--threads", type=int, default=1)
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    results = [
        bench_case("2-300-200-3", 2, 3, True, a.steps, a.calls),
        bench_case("54-300-200-8", 54, 8, False, a.steps, a.calls),
    ]
    print(json.dumps({"torch": torch.__version__, "threads": a.threads, "results": results}))


if __name__ == "__main__":
    main()
