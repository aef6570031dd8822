"""Value-DICE's gradient step in PyTorch: a port of the authors' update (google-research's
`value_dice/value_dice.py`, TF2) timed on one or more torch threads.

    python3 tools/bench_value_dice.py --obs 18 --act 6 --steps 300 --threads 1

The set-up of the authors' HalfCheetah runs and of bco's `value-dice` defaults: the nu network
(state, action -> 1) and the actor (state -> mean, log std) 256-256 ReLU, batch 256 of expert
and of replay transitions, discount 0.99, replay regularization 0.1, gradient penalty 10 on
interpolations of expert and replay inputs (current and next), the actor's orthogonal
regularization 1e-4, Adam (epsilon 1e-7) for both, nu lr 1e-3, actor lr 1e-5. HalfCheetah's
17 observations plus the absorbing indicator make 18 inputs. As in the release, one forward
pass gives the objective, and the two networks take their gradients from it separately: nu's
of the objective plus the penalty, the actor's of minus the objective plus its regularization.
The data is random (the arithmetic does not depend on it).

Prints one line: `torch value-dice: <updates/s> updates/s`. tools/bench_value_dice.sh runs it
beside bco. With `--products FILE` it times instead only the matrix products of bco's update
(listed by `cargo bench -p bco --bench value_dice_bound -- --list`) through torch.mm, the port's
library's limit for the same products.
"""

import argparse
import time

import torch
from torch import nn

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


def mlp(inp, out, hidden):
    layers, d = [], inp
    for h in hidden:
        layers += [nn.Linear(d, h), nn.ReLU()]
        d = h
    layers.append(nn.Linear(d, out))
    net = nn.Sequential(*layers)
    for m in net:
        if isinstance(m, nn.Linear):
            nn.init.orthogonal_(m.weight)
            nn.init.zeros_(m.bias)
    return net


class Actor(nn.Module):
    def __init__(self, obs, act, hidden):
        super().__init__()
        self.act = act
        self.net = mlp(obs, 2 * act, hidden)

    def sample(self, s):
        out = self.net(s)
        mu, log_std = out[:, : self.act], out[:, self.act :]
        log_std = LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (torch.tanh(log_std) + 1)
        return torch.tanh(mu + log_std.exp() * torch.randn_like(mu))


def weighted_softmax(x, w):
    x = x - x.max()
    e = w * torch.exp(x)
    return e / e.sum()


def update(nu, actor, nu_opt, actor_opt, batch, cfg):
    e_s, e_a, e_next, r_s, r_a, r_next = batch
    gamma, alpha_r = cfg.discount, cfg.replay_regularization
    b = e_s.shape[0]
    pi_init = actor.sample(e_s)
    pi_e_next = actor.sample(e_next)
    pi_r_next = actor.sample(r_next)

    def nu_of(s, a):
        return nu(torch.cat([s, a], 1))

    nu_init = nu_of(e_s, pi_init)
    nu_e = nu_of(e_s, e_a)
    nu_e_next = nu_of(e_next, pi_e_next)
    nu_r = nu_of(r_s, r_a)
    nu_r_next = nu_of(r_next, pi_r_next)
    expert_diff = nu_e - gamma * nu_e_next
    replay_diff = nu_r - gamma * nu_r_next
    diff = torch.cat([expert_diff, replay_diff], 0)
    w = torch.cat([torch.full((b, 1), 1 - alpha_r), torch.full((b, 1), alpha_r)], 0) / b
    non_linear = (weighted_softmax(diff, w).detach() * diff).sum()
    linear = (1 - gamma) * (1 - alpha_r) * nu_init.mean() + alpha_r * replay_diff.mean()
    objective = non_linear - linear

    # Gradient penalty on interpolations (create_graph: its gradient reaches nu's weights).
    a = torch.rand(b, 1)
    inter = torch.cat(
        [
            a * torch.cat([e_s, e_a], 1) + (1 - a) * torch.cat([r_s, r_a], 1),
            a * torch.cat([e_next, pi_e_next.detach()], 1)
            + (1 - a) * torch.cat([r_next, pi_r_next.detach()], 1),
        ],
        0,
    ).requires_grad_(True)
    g = torch.autograd.grad(nu(inter).sum(), inter, create_graph=True)[0] + 1e-7
    penalty = ((g.square().sum(1).sqrt() - 1) ** 2).mean()

    orth = 0.0
    for m in actor.net:
        if isinstance(m, nn.Linear):
            wt = m.weight  # out x in; Keras' kernel is its transpose
            prod = wt @ wt.t()
            off = 1 - torch.eye(prod.shape[0])
            orth = orth + (prod * off).square().sum()

    nu_loss = objective + cfg.gradient_penalty * penalty
    pi_loss = -objective + cfg.orthogonal_regularization * orth
    nu_grads = torch.autograd.grad(nu_loss, list(nu.parameters()), retain_graph=True)
    pi_grads = torch.autograd.grad(pi_loss, list(actor.parameters()))
    for p, gr in zip(nu.parameters(), nu_grads):
        p.grad = gr
    for p, gr in zip(actor.parameters(), pi_grads):
        p.grad = gr
    nu_opt.step()
    actor_opt.step()


def products_rate(path, steps):
    """Updates/s of an update that did nothing but the matrix products listed in `path`
    (`cargo bench -p bco --bench value_dice_bound -- --list`: `m k n a_rs a_cs b_rs b_cs` a
    line), each through torch.mm (MKL) on tensors with those strides, made once."""
    shapes = [tuple(map(int, line.split())) for line in open(path) if line.strip()]
    ops = []
    for m, k, n, ars, acs, brs, bcs in shapes:
        a = torch.empty_strided((m, k), (ars, acs)).uniform_(-0.5, 0.5)
        b = torch.empty_strided((k, n), (brs, bcs)).uniform_(-0.5, 0.5)
        ops.append((a, b, torch.empty(m, n)))

    def one():
        for a, b, out in ops:
            torch.mm(a, b, out=out)

    for _ in range(10):
        one()
    t0 = time.perf_counter()
    for _ in range(steps):
        one()
    return steps / (time.perf_counter() - t0)


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--obs", type=int, default=18, help="state width (observation + absorbing)")
    p.add_argument("--act", type=int, default=6)
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--hidden", type=int, nargs="+", default=[256, 256])
    p.add_argument("--steps", type=int, default=300, help="timed updates (after 20 warm-up)")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--discount", type=float, default=0.99)
    p.add_argument("--replay-regularization", type=float, default=0.1)
    p.add_argument("--gradient-penalty", type=float, default=10.0)
    p.add_argument("--orthogonal-regularization", type=float, default=1e-4)
    p.add_argument(
        "--products",
        metavar="FILE",
        help="time only the products listed in FILE (value_dice_bound's --list) through MKL",
    )
    cfg = p.parse_args()
    torch.set_num_threads(cfg.threads)
    if cfg.products:
        rate = products_rate(cfg.products, cfg.steps)
        print(f"torch (MKL) products of an update: {rate:.1f} updates/s")
        return
    torch.manual_seed(0)
    nu = mlp(cfg.obs + cfg.act, 1, cfg.hidden)
    actor = Actor(cfg.obs, cfg.act, cfg.hidden)
    nu_opt = torch.optim.Adam(nu.parameters(), lr=1e-3, eps=1e-7)
    actor_opt = torch.optim.Adam(actor.parameters(), lr=1e-5, eps=1e-7)
    b, s, a = cfg.batch, cfg.obs, cfg.act
    batch = [
        torch.randn(b, s),
        torch.rand(b, a) * 2 - 1,
        torch.randn(b, s),
        torch.randn(b, s),
        torch.rand(b, a) * 2 - 1,
        torch.randn(b, s),
    ]
    for _ in range(20):
        update(nu, actor, nu_opt, actor_opt, batch, cfg)
    t0 = time.perf_counter()
    for _ in range(cfg.steps):
        update(nu, actor, nu_opt, actor_opt, batch, cfg)
    dt = time.perf_counter() - t0
    print(f"torch value-dice: {cfg.steps / dt:.1f} updates/s")


if __name__ == "__main__":
    main()
