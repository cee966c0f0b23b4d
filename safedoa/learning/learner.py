"""The physics-informed neural solution of Zubov's equation (Section IX).

W_N minimises, over collocation points x_i in X and data points z_i,

    Loss = mean_i (W_N(x_i) - W_N(f(x_i)) - xi(x_i) (1 - W_N(f(x_i))))^2     Zubov residual (1)
         + lambda_d mean_i (W_N(z_i) - W_hat(z_i))^2                          data loss
         + W_N(0)^2
         + decrease_weight mean_i ReLU((W_N(f(x_i)) - W_N(x_i)) / xi(x_i) + m (1 - W_N(f(x_i))))^2

(the last term, off in the paper's settings, m = decrease_margin in [0, 1), asks directly for
a share m of the decrease that the exact W has, W - W(f) = xi (1 - W(f)), which condition (c)
of Section X-B verifies; it is relative to xi, so it weighs the small decrease near the
origin as much as the large one far from it), with alpha(x) = mu * alpha_scale * |x|^2, mu = 40 / C_max, and the data targets
W_hat = 1 - exp(-mu V(z)) from simulated trajectories, W_hat = 1 when the trajectory leaves S,
diverges (|x|_inf > C_X) or has V > C_max (the two cases of Section IX).

After the `epochs` epochs, `refine_rounds` rounds of counterexample-guided refinement
(`counterexamples`): each samples X afresh, finds the points below `refine_level` where W_N
breaks the conclusion of condition (c) (Section X-B) -- a decrease short of the margin above,
or x outside S or f(x) outside X -- adds jittered copies of them to the collocation points
(decrease) or to the data points (targets W_hat by simulation, 1 in an obstacle), and trains one
epoch with the decrease weight `refine_weight`. The trained W_N of a smooth network rounds off
the jump of W to 1 at an obstacle and so tends to rise along trajectories that skim it; these
rounds are what let the certified levels reach those regions.

Then `guided_rounds` rounds guided by the verifier (`guided_points`): each runs the shell
form's level search (condition (s), Section X-B, with the quadratic certificate of the
system) at `guided_boxes` boxes, which certifies a level w2 and meets the counterexample that
bounds it; the points that break the conclusion of (s) are sampled as above, but only just
above that counterexample (W_N < its W_N + `guided_frontier`), and join it; and
`guided_steps` steps train the fit (the loss above) together with the decrease term on these
points alone, at the weight `guided_weight`. The frontier moves up with w2, so each round
repairs the decrease where the certified level stops and nowhere else, which keeps the fit.
Training returns the network, among those the rounds started from and the last, whose
certified core {W_N <= w2} holds the largest share of X (on a grid; the model's metadata says
which: `guided_kept`, the epochs it had). `settings_for` turns 40 such rounds on for systems
other than the paper's in 1-D and 2-D, and in 3-D 5 sampled rounds with `refine_weight` 0.

With disturbances (x+ = f(x, theta), theta in the box Theta at every step; ours, beyond the
paper: the book's chapter 18, "A robust safe DOA") W_N learns the robust Zubov equation
W(x) = sup_theta [1 - (1 - W(f(x, theta))) exp(-alpha(x))]: wherever W_N(f(x)) enters above,
it is max_j W_N(f(x, theta_j)) over a theta set (`theta_set`: Theta's vertices and
`theta_samples` uniform points, drawn afresh every epoch and round), and the data targets are
those of the adversaries (`robust.adversarial_values`: 1 where one of them breaks z, else from
the largest sum of alpha along their trajectories). On Theta = {theta0} the theta set is theta0
alone and this is the nominal learner at theta0, number for number.

`Settings` holds every knob, by name; `PROFILES` gives the paper's settings ("paper") and
small ones for tests and CI ("quick"), both run by the same `train`. Training is
deterministic for a seed on one machine (CPU), shows a progress bar per epoch, writes a
checkpoint after every epoch (atomically) and can resume from it.
"""
from __future__ import annotations

import copy
import dataclasses
import json
import math
import os
import platform
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from ..base import kernels
from ..base.fileio import atomic_write
from ..certificates.certificate import find_shell_level
from ..certificates.quadratic import quadratic_certificate
from ..enclosures.network import MLP
from ..problem.systems import System
from ..search.verify import Budget
from ..truth.values import CONVERGED, ValueFunctions, grid_axes, grid_points


@dataclass(frozen=True)
class Settings:
    """Training settings (Section IX). alpha(x) = mu * alpha_scale |x|^2 with mu = 40 / c_max.
    `alpha_scale` 1.0 is what the paper authors' training code uses (alpha = mu |x|^2; the
    paper's text writes dt |x|^2), and `settings_for` keeps it for the paper's systems.
    "auto" (the default for every other system) chooses it from simulated data
    (`auto_alpha_scale`): any positive definite alpha gives a Zubov equation with the same
    DOA, and a scale that spreads W_hat over [0, 1] is one a small tanh network can fit.

    Three additions to the paper's training are on by default, because they make the trained
    W_N certifiable far more often and on a larger region (condition (c) fails on tiny positive
    decrements otherwise): the relative decrease term (`decrease_weight`, `decrease_margin`),
    a share `focus` of the collocation points near the origin, and `refine_rounds` rounds of
    counterexample-guided refinement after the `epochs` epochs (`counterexamples`).
    `decrease_weight=0 focus=0 refine_rounds=0` is the paper's training."""

    hidden: tuple = (30, 30)
    collocation: int = 300_000
    data: int = 3000
    epochs: int = 20
    lr: float = 1e-3
    batch: int = 32
    lambda_d: float = 1.0
    c_max: float = 2000.0
    alpha_scale: float | str = "auto"
    data_max_steps: int = 5000
    decrease_weight: float = 0.01
    focus: float = 0.3
    focus_scale: float = 0.2
    decrease_margin: float = 0.5
    refine_rounds: int = 5
    refine_sample: int = 200_000
    refine_level: float = 0.95
    refine_max: int = 10_000
    refine_copies: int = 20
    refine_jitter: float = 0.02
    refine_weight: float = 1.0
    refine_lr: float = 3e-4
    guided_rounds: int = 0
    guided_boxes: int = 30_000
    guided_frontier: float = 0.2
    guided_steps: int = 800
    guided_weight: float = 0.2
    theta_samples: int = 4
    device: str = "cpu"
    dtype: str = "float32"

    def __post_init__(self):
        object.__setattr__(self, "hidden", tuple(int(h) for h in self.hidden))
        checks = {"collocation": self.collocation > 0, "data": self.data >= 0, "epochs": self.epochs > 0,
                  "lr": self.lr > 0, "batch": self.batch > 0, "lambda_d": self.lambda_d >= 0, "decrease_weight": self.decrease_weight >= 0,
                  "focus": 0 <= self.focus <= 1, "focus_scale": 0 < self.focus_scale <= 1,
                  "refine_rounds": self.refine_rounds >= 0, "refine_sample": self.refine_sample > 0,
                  "refine_level": 0 < self.refine_level <= 1, "refine_max": self.refine_max >= 0,
                  "refine_copies": self.refine_copies > 0, "refine_jitter": self.refine_jitter >= 0,
                  "refine_weight": self.refine_weight >= 0, "refine_lr": self.refine_lr > 0,
                  "guided_rounds": self.guided_rounds >= 0, "guided_boxes": self.guided_boxes > 0,
                  "guided_frontier": self.guided_frontier > 0, "guided_steps": self.guided_steps > 0,
                  "guided_weight": self.guided_weight >= 0, "theta_samples": self.theta_samples >= 0,
                  "c_max": self.c_max > 0,
                  "alpha_scale": self.alpha_scale == "auto" or (isinstance(self.alpha_scale, (int, float))
                                                                and self.alpha_scale > 0),
                  "data_max_steps": self.data_max_steps > 0,
                  "hidden": len(self.hidden) > 0 and all(h > 0 for h in self.hidden),
                  "dtype": self.dtype in ("float32", "float64")}
        bad = [k for k, ok in checks.items() if not ok]
        if bad:
            raise ValueError(f"invalid training setting(s): {', '.join(f'{k}={getattr(self, k)!r}' for k in bad)}")

    @property
    def mu(self) -> float:
        return 40.0 / self.c_max

    @classmethod
    def of(cls, recorded: dict | None) -> "Settings | None":
        """The settings recorded in a model's metadata (None if there are none)."""
        return cls().replace(**recorded) if recorded else None

    def replace(self, **changes) -> "Settings":
        """A copy with settings changed by name; an unknown name is an error."""
        names = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(changes) - names)
        if unknown:
            raise ValueError(f"unknown training setting(s) {', '.join(unknown)}; known: {', '.join(sorted(names))}")
        return dataclasses.replace(self, **changes)

    def parse(self, assignments: list[str]) -> "Settings":
        """Apply `key=value` strings (from `--set`), values read as JSON where they parse."""
        changes = {}
        for item in assignments or []:
            if "=" not in item:
                raise ValueError(f"--set expects key=value, got {item!r}")
            k, v = item.split("=", 1)
            try:
                value = json.loads(v)
            except json.JSONDecodeError:
                value = v
            if k == "hidden" and isinstance(value, (int, str)):
                value = tuple(int(h) for h in str(value).replace("x", ",").split(","))
            changes[k.strip()] = value
        return self.replace(**changes)


# the paper's settings (Section XI) and a quick profile for tests and CI, per dimension (n <= 2,
# n = 3, n >= 4). The quick 2-D networks train on 40000 points with refinement rounds of at
# most 1000 points in 5 copies each (100000, 2500 and 20 before: 3x fewer steps, and 4x fewer
# simulated targets, which cost the slow two-machine system 20 s a round).
PROFILES = {
    "paper": {2: Settings(), 3: Settings(),
              4: Settings(hidden=(50, 50), collocation=1_000_000, data=20_000, c_max=20_000.0)},
    "quick": {2: Settings(collocation=40_000, data=3000, epochs=20, batch=64, refine_sample=100_000, refine_max=1000,
                          refine_copies=5),
              3: Settings(collocation=100_000, data=3000, epochs=20, batch=64, refine_sample=100_000, refine_max=2500),
              4: Settings(hidden=(50, 50), collocation=30_000, data=1000, epochs=10, batch=128,
                          c_max=20_000.0, data_max_steps=2000, refine_sample=50_000, refine_max=1000)},
}


PAPER_SCALE = 1.0  # alpha = mu |x|^2, the paper authors' scale, kept for the paper's systems

# Systems other than the paper's: the automatic scale, and neither the decrease term nor the
# sampled refinement rounds, which trade the fit of W_hat for a decrease that, with the
# automatic scale, costs more than it gives. Measured in the quick profile (tests/user_systems.py,
# seed 0): best IoU with the true safe DOA, fast map 0.843 -> 0.882 and its neural ROA
# 61% -> 71% of the safe DOA; slow Euler system 0.707 -> 0.909.
# The quick profile's extra epochs (30, not 20) make up for the refinement's. Its batches of
# 256 at lr 3e-3 (not 64 at 1e-3) take a quarter of the steps an epoch: in 2-D best IoU 0.868
# and 0.900 on the fast map and the slow Euler system (batches of 64: 0.882, 0.909); the 3-D
# map takes 60 such epochs, half the steps of 30 epochs of 64 (best IoU on a 25^3 grid 0.865,
# against 0.855; 30 epochs of 256: 0.847). The paper's systems keep batches of 64: the
# two-machine network trained on 256 certifies half the neural ROA.
# In 1-D and 2-D, 40 rounds guided by the verifier follow (`GUIDED_USER`): they repair the
# decrease where the certified level stops and keep the fit. `benchmarks/learner.py` (issue 29):
# the neural core of the four 2-D systems of tests/user_systems.py grows from 17-65% of the
# safe DOA to 55-78%, best IoU 0.87-0.94, the grown region unchanged. Frontier 0.2 was chosen on a
# prototype of the rounds, on the pendulum with two obstacles (a frontier of 0.1 and 400 steps
# a round: a core of 29-36%, not 52%), and weight 0.2 on the library's rounds there (weight
# 0.1: a core of 49.3%, best IoU 0.926; 60 rounds of 0.1: 48.6%; weight 0.2: 54.9%, 0.942;
# weight 1 in the prototype: best IoU 0.78); at most 1000 points a round in 5 copies,
# jittered by 0.01 of X. In 3-D they stay off: a round's search of 30000 boxes certified next
# to nothing there (the 3-D map: w2 about 0.01, counterexamples at W_N = 0.75, measured before
# the level search's split rule was mended), and the search that reaches them takes 416000.
GUIDED_USER = {"guided_rounds": 40, "refine_jitter": 0.01, "refine_max": 1000, "refine_copies": 5}
# In 3-D, 5 sampled refinement rounds without the decrease term (refine_weight 0) instead: the
# points where W_N is low at an obstacle (or f leaves X) join the data with their simulated
# targets, and where the decrease fails the collocation points. The fit's ramp up to 1 at the
# 3-D map's obstacle moves outwards: its counterexample rises from W_N 0.45 to 0.73, best IoU
# 0.865 -> 0.870, and the neural core from 45.7% to 69.5% of the safe DOA (benchmarks/learner.py,
# once the level search also splits where its bound of W_N is loose: `verify._classify`).
SAMPLED_USER = {"refine_rounds": 5, "refine_weight": 0.0}
USER = {"paper": {"alpha_scale": "auto", "decrease_weight": 0.0, "refine_rounds": 0},
        "quick": {"alpha_scale": "auto", "decrease_weight": 0.0, "refine_rounds": 0, "epochs": 30,
                  "collocation": 100_000}}
USER_QUICK = {2: {"batch": 256, "lr": 3e-3}, 3: {"batch": 256, "lr": 3e-3, "epochs": 60}, 4: {}}


def settings_for(system: System, profile: str = "quick") -> Settings:
    """The profile's settings for `system`: for the paper's three systems the paper's scale
    of alpha and our training additions (so that their reproduction is unchanged); for any
    other, the automatic scale and the changes of `USER`, in 1-D and 2-D the guided rounds
    (`GUIDED_USER`) and in 3-D sampled rounds that train no decrease (`SAMPLED_USER`)."""
    from ..problem.systems import REGISTRY

    if profile not in PROFILES:
        raise ValueError(f"unknown profile {profile!r}; known: {', '.join(PROFILES)}")
    s = PROFILES[profile][min(max(system.n, 2), 4)]
    if system.name in REGISTRY:
        return s.replace(alpha_scale=PAPER_SCALE)
    return s.replace(**(USER[profile] | (USER_QUICK[min(max(system.n, 2), 4)] if profile == "quick" else {})
                        | (GUIDED_USER if system.n <= 2 else SAMPLED_USER if system.n == 3 else {})))


def auto_alpha_scale(system: System, s: Settings, seed: int = 0, points: int = 2000) -> float:
    """The alpha_scale a with which the median of W_hat over sampled points whose trajectories
    converge safely is 1/2. V is linear in alpha, so a = ln 2 / median(V_1), V_1 the value at
    alpha_scale 1. The points (min(`points`, data), at least 200) are drawn uniformly in X from
    a generator of their own, so the rest of training draws the same random numbers."""
    gen = torch.Generator().manual_seed(10_007 * seed + 1)
    k = max(200, min(points, s.data))
    lo, hi = torch.from_numpy(system.lo), torch.from_numpy(system.hi)
    z = lo + (hi - lo) * torch.rand(k, system.n, generator=gen, dtype=torch.float64)
    sim = ValueFunctions(system.nominal(), alpha_scale=1.0, mu=s.mu, max_steps=s.data_max_steps).simulate(z)
    V = sim.V[(sim.outcome == CONVERGED) & (sim.V > 0)]
    if V.numel() == 0:
        raise ValueError(f"{system.name}: none of {k} sampled trajectories converges safely in {s.data_max_steps} "
                         "steps, so no scale of alpha can be chosen from them; set alpha_scale (--set alpha_scale=...)")
    return float(np.log(2.0) / torch.median(V))


def resolve(system: System, s: Settings, seed: int = 0) -> Settings:
    """The settings with an "auto" alpha_scale replaced by `auto_alpha_scale`'s choice."""
    return s.replace(alpha_scale=auto_alpha_scale(system, s, seed)) if s.alpha_scale == "auto" else s


def value_functions(system: System, s: Settings) -> ValueFunctions:
    """The scaled value functions the network learns (alpha = mu * alpha_scale |x|^2); with
    disturbances, those of the system at Theta's centre (gamma, alpha and xi are of x alone)."""
    if s.alpha_scale == "auto":
        raise ValueError("alpha_scale 'auto' is chosen when training starts (train.resolve)")
    return ValueFunctions(system.nominal(), alpha_scale=s.alpha_scale, mu=s.mu, max_steps=s.data_max_steps)


def data_targets(system: System, s: Settings, z: torch.Tensor) -> torch.Tensor:
    """W_hat at the data points (Section IX): 1 - exp(-mu V), or 1 when the trajectory
    leaves S, diverges, is undecided, or has V > C_max (mu V > 40). With disturbances, V is
    the largest of the adversaries' sums and the target 1 where any of them breaks z
    (`robust.adversarial_values`)."""
    cap = s.mu * s.c_max  # above it the target is 1 however the trajectory ends: it stops there
    vf = value_functions(system, s)
    if system.disturbances:
        from ..truth.robust import adversarial_values

        V = adversarial_values(system, vf, z.double(), cap=cap)
        return torch.where(V <= cap, -torch.expm1(-V), torch.ones_like(V))
    sim = vf.simulate(z.double(), cap=cap)
    V = sim.V
    ok = (sim.outcome == CONVERGED) & (V <= cap)
    return torch.where(ok, -torch.expm1(-V), torch.ones_like(V))


def theta_set(system: System, s: Settings, key: int = 0) -> torch.Tensor:
    """The values theta_j (m, p) at which W_N(f(x, theta_j)) is taken, its max standing for
    the sup over Theta of the robust Zubov equation: Theta's vertices (where a map affine in
    theta is extreme) and `theta_samples` uniform points, drawn from a generator of their own
    seeded by `key`, so that the rest of training draws the same numbers. Without
    disturbances one empty row (f(x) itself); on Theta = {theta0}, theta0 alone."""
    if not system.disturbances:
        return torch.zeros(1, 0, dtype=torch.float64)
    from ..truth.robust import vertices

    lo, hi = (torch.from_numpy(b) for b in system.Theta)
    u = torch.rand(s.theta_samples, len(lo), generator=torch.Generator().manual_seed(key), dtype=torch.float64)
    return torch.unique(torch.cat([torch.from_numpy(vertices(system)), lo + (hi - lo) * u]), dim=0)


def images(system: System, x: torch.Tensor, thetas: torch.Tensor) -> torch.Tensor:
    """f(x, theta_j) for every row of x (N, n) and of `thetas` (m, p): (N, m, n); without
    disturbances (p = 0) f(x) as (N, 1, n)."""
    if not system.disturbances:
        return system.f_torch(x)[:, None]
    t = thetas.to(x.dtype)
    return torch.stack([system.f_theta_torch(x, t[j].expand(len(x), -1)) for j in range(len(t))], 1)


def next_value(net, fx):
    """max_j W_N(f(x, theta_j)) from the images fx (N, m, n) of `images` (or f(x), (N, n))."""
    fx = fx[:, None] if fx.ndim == 2 else fx
    return net(fx.reshape(-1, fx.shape[-1]))[:, 0].reshape(fx.shape[:2]).amax(1)


def zubov_residual(net, x, fx, xi):
    """W_N(x) - W_N(f(x)) - xi(x) (1 - W_N(f(x))) at each point (equation (1)); with images at
    several theta (`images`), W_N(f(x)) their max: the robust Zubov equation's residual."""
    w, wf = net(x)[:, 0], next_value(net, fx)
    return w - wf - xi * (1 - wf)


def decrease_loss(w, wf, xi, margin: float):
    """mean ReLU((W_N(f(x)) - W_N(x)) / xi(x) + margin (1 - W_N(f(x))))^2: the share of the
    exact decrease W - W(f) = xi (1 - W(f)) that W_N falls short of, relative to xi."""
    return torch.relu((wf - w) / xi.clamp(min=1e-12) + margin * (1 - wf)).pow(2).mean()


def values_at(net, x, fx, more=None):
    """W_N(x), W_N(f(x)) (with images at a theta set, (k, j, n) as `images` gives, their max)
    and W_N at the points `more`, from one pass of the network over them stacked."""
    fx = fx[:, None] if fx.ndim == 2 else fx
    (k, j, n) = fx.shape
    more = x[:0] if more is None else more
    out = net(torch.cat([x, fx.reshape(-1, n), more]))[:, 0]
    return out[:k], out[k:k + k * j].reshape(k, j).amax(1), out[k + k * j:]


def loss_terms(net, x, fx, xi, z, w_hat, s: Settings):
    """(total, residual, data, origin, decrease) losses of a batch. The network runs once, on
    x, f(x), the data points and the origin stacked (a tiny network's step costs what its
    number of operations costs, not its batch size). fx: f(x) (k, n), or the images at the
    theta set (k, j, n, `images`), W_N(f(x)) then their max."""
    w, wf, rest = values_at(net, x, fx, torch.cat([z, torch.zeros(1, x.shape[1], dtype=x.dtype, device=x.device)]))
    m = z.shape[0]
    wz, zero = rest[:m], rest[-1] ** 2
    res = (w - wf - xi * (1 - wf)).pow(2).mean()
    dat = (wz - w_hat).pow(2).mean() if m else torch.zeros((), dtype=x.dtype, device=x.device)
    with torch.set_grad_enabled(bool(s.decrease_weight) and torch.is_grad_enabled()):  # weight 0: recorded only
        dec = decrease_loss(w, wf, xi, s.decrease_margin)
    total = res + s.lambda_d * dat + zero
    return (total + s.decrease_weight * dec if s.decrease_weight else total), res, dat, zero, dec


def make_network(n: int, hidden: tuple, dtype, gen: torch.Generator) -> torch.nn.Sequential:
    """A tanh MLP n -> hidden... -> 1, initialised from `gen` (Glorot uniform, zero bias)."""
    sizes = (n, *hidden, 1)
    layers = []
    for i in range(len(sizes) - 1):
        lin = torch.nn.Linear(sizes[i], sizes[i + 1], dtype=dtype)
        bound = float(np.sqrt(6.0 / (sizes[i] + sizes[i + 1])))
        with torch.no_grad():
            lin.weight.copy_(torch.rand(lin.weight.shape, generator=gen, dtype=dtype) * 2 * bound - bound)
            lin.bias.zero_()
        layers.append(lin)
        if i < len(sizes) - 2:
            layers.append(torch.nn.Tanh())
    return torch.nn.Sequential(*layers)


POINTS = ("x", "fx", "xi", "z", "w_hat")


@dataclass
class Dataset:
    """The training points in float64 (cast to the network's dtype where they are used)."""

    x: torch.Tensor  # collocation points
    fx: torch.Tensor  # their images (N, m, n) at the theta set (`images`)
    xi: torch.Tensor
    z: torch.Tensor  # data points
    w_hat: torch.Tensor
    time_s: float


def make_dataset(system: System, s: Settings, gen: torch.Generator, thetas: torch.Tensor) -> Dataset:
    """Uniform collocation and data points in X (a share `focus` of the collocation points
    in focus_scale * X, where W is small and its decrease too); f (at `thetas`), xi and
    targets once."""
    t0 = time.perf_counter()
    lo, hi = torch.from_numpy(system.lo), torch.from_numpy(system.hi)
    x = lo + (hi - lo) * torch.rand(s.collocation, system.n, generator=gen, dtype=torch.float64)
    k = int(s.focus * s.collocation)  # a share of the points near the origin, in focus_scale * X
    x[:k] *= s.focus_scale
    z = lo + (hi - lo) * torch.rand(s.data, system.n, generator=gen, dtype=torch.float64)
    xi = value_functions(system, s).xi(x)
    return Dataset(x, images(system, x, thetas), xi, z, data_targets(system, s, z), time.perf_counter() - t0)


def counterexamples(system: System, net: torch.nn.Module, s: Settings, gen: torch.Generator,
                    level: float | None = None, extra=None, thetas: torch.Tensor | None = None):
    """Points for one refinement round: sample `refine_sample` points uniformly in X and keep,
    among those with W_N(x) < `level` (refine_level unless given), (1) where the decrease is short of the margin,
    (W_N(f(x)) - W_N(x)) / xi(x) + m (1 - W_N(f(x))) > 0 with x in S and f(x) in X, and (2)
    where x is outside S or f(x) outside X; at most `refine_max` of each (in sampled order),
    each repeated `refine_copies` times with Gaussian jitter of `refine_jitter` times the box
    width, clipped to X; `extra` points (a list) join the decrease points. Evaluated in
    float64. With disturbances f(x) is taken at every theta of `thetas` (default
    `theta_set`'s first): W_N(f(x)) their max, f(x) in X at all of them.
    Returns (decrease points, unsafe points, counts)."""
    lo, hi = torch.from_numpy(system.lo), torch.from_numpy(system.hi)
    x = lo + (hi - lo) * torch.rand(s.refine_sample, system.n, generator=gen, dtype=torch.float64)
    fx = images(system, x, theta_set(system, s) if thetas is None else thetas)
    net64 = copy.deepcopy(net).to("cpu", torch.float64)
    with torch.no_grad():
        w, wf = net64(x)[:, 0], next_value(net64, fx)
    xi = value_functions(system, s).xi(x)
    below = w < (s.refine_level if level is None else level)
    ok = (system.g_torch(x) < 1) & system.in_box(fx.reshape(-1, system.n)).reshape(fx.shape[:2]).all(1)
    short = (wf - w) / xi.clamp(min=1e-300) + s.decrease_margin * (1 - wf) > 0
    found = {"decrease": x[below & ok & short][:s.refine_max], "unsafe": x[below & ~ok][:s.refine_max]}
    if extra:
        found["decrease"] = torch.cat([found["decrease"], torch.tensor(extra, dtype=torch.float64)])

    def jitter(p):
        p = p.repeat(s.refine_copies, 1)
        p = p + s.refine_jitter * (hi - lo) * torch.randn(p.shape, generator=gen, dtype=torch.float64)
        return torch.minimum(torch.maximum(p, lo), hi)

    return jitter(found["decrease"]), jitter(found["unsafe"]), {k: len(v) for k, v in found.items()}


def guided_points(system: System, net: torch.nn.Module, s: Settings, gen: torch.Generator, quad,
                  thetas: torch.Tensor | None = None):
    """Points for one round guided by the verifier: the shell form's level search for (s)
    (`certificate.find_shell_level`, `guided_boxes` boxes: a count) with the quadratic
    certificate `quad` certifies w2 for the network as `train` returns it (W_N(0) = 0) and
    meets the counterexample that bounds it; `counterexamples` then samples the points that
    break the conclusion of (s) below W_N there + `guided_frontier` (W_N at the counterexample
    is w2 to the search's tolerance, or above it when the budget ran out first, as it can in
    3-D) and adds that counterexample.
    Returns (decrease points, unsafe points, counts, w2 and the core's share of X)."""
    lv, core, shift = guided_level(system, net, s, quad)  # shift: W_N(0) of `net`, which `counterexamples` evaluates
    cex = lv.search.counterexample
    met = lv.w2 if cex is None else lv.search.upper  # the counterexample's level: above w2 when the budget ran out
    xd, xu, found = counterexamples(system, net, s, gen, level=met + shift + s.guided_frontier,
                                    extra=None if cex is None else [cex[:system.n]], thetas=thetas)
    return xd, xu, found | {"w2": lv.w2, "core": core}


def guided_level(system: System, net: torch.nn.Module, s: Settings, quad):
    """The shell form's search for `net` (as `train` returns it: W_N(0) = 0) within
    `guided_boxes` boxes, and the share of X that its certified core {W_N <= w2} holds,
    counted on a grid of about 10^5 points (the same points every round), and W_N(0) of `net`
    (the shift `pinned` takes off)."""
    mlp = pinned(MLP.from_module(net))
    lv = find_shell_level(system, mlp, quad.P, quad.c2, budget=Budget(boxes=s.guided_boxes))
    x = torch.from_numpy(grid_points(grid_axes(system, max(2, round(1e5 ** (1 / system.n))))))
    with torch.no_grad():
        core = float((mlp.module()(x)[:, 0] <= lv.w2).double().mean())
    return lv, core, mlp.metadata["origin_shift"]


class Adam:
    """Adam (Kingma and Ba; torch.optim.Adam's update and defaults) on the parameters as one
    flat vector, whose views they become. A tiny network's step costs what its number of
    operations costs: torch.optim.Adam's per-parameter bookkeeping took 3 of a step's 4 ms
    on a 2-core CPU, these six operations a tenth of a millisecond."""

    def __init__(self, params, lr: float, betas=(0.9, 0.999), eps: float = 1e-8):
        self.params, self.lr, self.betas, self.eps = list(params), lr, betas, eps
        self.flat = torch.cat([p.detach().reshape(-1) for p in self.params])
        at = 0
        for p in self.params:
            p.data = self.flat[at:at + p.numel()].view_as(p)
            at += p.numel()
        self.t, self.m, self.v = 0, torch.zeros_like(self.flat), torch.zeros_like(self.flat)

    def zero_grad(self):
        for p in self.params:
            p.grad = None

    def step(self):
        g = torch.cat([p.grad.reshape(-1) for p in self.params])
        (b1, b2), self.t = self.betas, self.t + 1
        self.m.mul_(b1).add_(g, alpha=1 - b1)
        self.v.mul_(b2).addcmul_(g, g, value=1 - b2)
        denom = (self.v.sqrt() / math.sqrt(1 - b2 ** self.t)).add_(self.eps)
        self.flat.addcdiv_(self.m, denom, value=-self.lr / (1 - b1 ** self.t))

    def state_dict(self) -> dict:
        return {"t": self.t, "m": self.m.clone(), "v": self.v.clone()}

    def load_state_dict(self, state: dict):
        self.t = state["t"]
        self.m.copy_(state["m"])
        self.v.copy_(state["v"])


GUIDED = ("gx", "gfx", "gxi")  # the guided rounds' decrease points, f there and xi there


def _epoch(net, opt, points, s: Settings, gen) -> list:
    """One epoch over the collocation points in random batches, each with a batch of data
    points drawn with replacement; the mean loss terms."""
    x, fx, xi, z, w_hat = points
    n_batches = (x.shape[0] + s.batch - 1) // s.batch
    perm = torch.randperm(x.shape[0], generator=gen).to(x.device)
    zperm = torch.randint(0, max(z.shape[0], 1), (n_batches, min(s.batch, z.shape[0])), generator=gen).to(x.device)
    # each epoch's points gathered once in batch order: a batch is then a view (the same values)
    px, pfx, pxi = x[perm], fx[perm], xi[perm]
    pz, pw = z[zperm.reshape(-1)], w_hat[zperm.reshape(-1)]
    sums = torch.zeros(5, dtype=torch.float64)
    m = zperm.shape[1]
    for b in range(n_batches):
        i, j = b * s.batch, (b + 1) * s.batch
        terms = loss_terms(net, px[i:j], pfx[i:j], pxi[i:j], pz[b * m:(b + 1) * m], pw[b * m:(b + 1) * m], s)
        opt.zero_grad()
        terms[0].backward()
        opt.step()
        sums += torch.stack(terms).detach().to("cpu", torch.float64)
    return (sums / n_batches).tolist()


def _guided_steps(net, opt, points, guided, s: Settings, gen) -> list:
    """`guided_steps` steps, each on a batch of collocation points, one of data points and one
    of the guided rounds' points, drawn with replacement: the loss of `loss_terms` plus
    guided_weight times the decrease term on the guided points. The mean terms, that last one
    sixth."""
    x, fx, xi, z, w_hat = points
    gx, gfx, gxi = guided
    sums = torch.zeros(6, dtype=torch.float64)
    for _ in range(s.guided_steps):
        i = torch.randint(0, x.shape[0], (s.batch,), generator=gen).to(x.device)
        j = torch.randint(0, max(z.shape[0], 1), (min(s.batch, z.shape[0]),), generator=gen).to(x.device)
        terms = loss_terms(net, x[i], fx[i], xi[i], z[j], w_hat[j], s)
        dec = torch.zeros((), dtype=x.dtype, device=x.device)
        if gx.shape[0]:  # none when the search met no counterexample and the sample found none
            a = torch.randint(0, gx.shape[0], (s.batch,), generator=gen).to(x.device)
            w, wf, _ = values_at(net, gx[a], gfx[a])
            dec = decrease_loss(w, wf, gxi[a], s.decrease_margin)
        total = terms[0] + s.guided_weight * dec
        opt.zero_grad()
        total.backward()
        opt.step()
        sums += torch.stack([total, *terms[1:], dec]).detach().to("cpu", torch.float64)
    return (sums / s.guided_steps).tolist()


def unrefined(s: Settings) -> Settings:
    """The settings of the network as it is after the `epochs` epochs, before any refinement."""
    return s.replace(refine_rounds=0, guided_rounds=0)


def checkpoint_path(out: Path) -> Path:
    return out.with_name(out.name + ".ckpt")


def train(system: System, settings: Settings, seed: int = 0, out: str | Path | None = None,
          resume: bool = False, progress: bool = True, callback=None,
          before_refinement: str | Path | None = None) -> MLP:
    """Train W_N: `epochs` epochs at `lr`, then `refine_rounds` refinement epochs
    (`counterexamples`) and `guided_rounds` rounds guided by the verifier (`guided_points`)
    with a fresh Adam at `refine_lr`; return it as an `MLP` whose metadata
    records the run (the counterexamples each round found, in its history). The epochs before
    refinement draw the same random numbers whatever the refinement settings, so
    `refine_rounds=0` gives the network as it was before its refinement rounds.

    With `out`, a checkpoint `out.ckpt` is written after every epoch and the model is saved
    to `out` at the end (both atomically; the checkpoint is then removed). `resume` continues
    from the checkpoint's last completed epoch (same settings and seed required); a resumed
    run ends with the same weights as an uninterrupted one. `callback(epoch, history)` is
    called after each epoch's checkpoint (for logging or stopping; an exception from it
    stops training as Ctrl-C does, leaving the checkpoint). `before_refinement`: a model file
    to which the network is also saved as it is after the `epochs` epochs, as training with
    no refinement rounds (`unrefined`) would save it (written when the refinement rounds
    start). The history has a row per epoch and round: the mean loss terms, the points a
    round added and, in a guided round, the level w2 its search certified before it trained."""
    s = resolve(system, settings, seed)
    device = torch.device(s.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError("device 'cuda' was asked for but CUDA is not available")
    dt = getattr(torch, s.dtype)
    gen = torch.Generator().manual_seed(seed)
    thetas = lambda epoch: theta_set(system, s, key=100_003 * seed + epoch)  # noqa: E731  # afresh every epoch
    data = make_dataset(system, s, gen, thetas(0))
    net = make_network(system.n, s.hidden, dt, gen).to(device)
    adam = lambda epoch: Adam(net.parameters(), lr=s.lr if epoch < s.epochs else s.refine_lr)  # noqa: E731
    opt = adam(0)
    history, start, times = [], 0, {"data_s": data.time_s, "epochs_s": []}
    added = {k: getattr(data, k)[:0] for k in POINTS} | {g: getattr(data, k)[:0] for g, k in zip(GUIDED, POINTS)}
    quad, best = None, None  # the quadratic certificate, for the guided rounds; their best network so far
    out = Path(out) if out is not None else None
    ckpt = checkpoint_path(out) if out is not None else None
    if resume:
        if ckpt is None or not ckpt.is_file():
            raise FileNotFoundError(f"no checkpoint to resume from ({ckpt})")
        state = torch.load(ckpt, weights_only=False)
        if state["settings"] != dataclasses.asdict(s) or state["seed"] != seed or state["system"] != system.name:
            raise ValueError(f"checkpoint {ckpt} was written for other settings, seed or system")
        net.load_state_dict(state["net"])
        opt = adam(state["epoch"] - 1)
        opt.load_state_dict(state["opt"])
        gen.set_state(state["gen"])
        history, start, times, added = state["history"], state["epoch"], state["times"], state["added"]
        best = state["best"]
    vf = value_functions(system, s)

    def joined(keys, epoch):  # the points with those added, on the device; with disturbances, f afresh
        x, fx, *rest = (torch.cat([getattr(data, k, added[k][:0]), added[k]]) for k in keys)
        if system.disturbances:
            fx = images(system, x, thetas(epoch))
        return tuple(v.to(device, dt) for v in (x, fx, *rest))

    total_epochs = s.epochs + s.refine_rounds + s.guided_rounds
    bar = tqdm(range(start, total_epochs), desc=f"train {system.name}", unit="epoch", disable=not progress,
               initial=start, total=total_epochs)
    for epoch in bar:
        te = time.perf_counter()
        found, ls = {}, s
        if epoch >= s.epochs:  # a refinement round: add the counterexamples of the current W_N
            if epoch == s.epochs:
                opt = adam(epoch)
            th = thetas(epoch)
            if epoch >= s.epochs + s.refine_rounds:  # guided by the verifier: its points train the decrease apart
                quad = quad or quadratic_certificate(system)
                xd, xu, found = guided_points(system, net, s, gen, quad, thetas=th)
                if best is None or found["core"] > best["core"]:  # the network after `epoch` epochs
                    best = {"core": found["core"], "epochs": epoch, "net": copy.deepcopy(net.state_dict())}
                new = {"gx": xd, "gfx": images(system, xd, th), "gxi": vf.xi(xd)}
            else:
                xd, xu, found = counterexamples(system, net, s, gen, thetas=th)
                new = {"x": xd, "fx": images(system, xd, th), "xi": vf.xi(xd)}
                ls = s.replace(decrease_weight=s.refine_weight)
            new |= {"z": xu, "w_hat": data_targets(system, s, xu)}
            added = added | {k: torch.cat([added[k], v]) for k, v in new.items()}
        points = joined(POINTS, epoch)
        if epoch >= s.epochs + s.refine_rounds:
            mean = _guided_steps(net, opt, points, joined(GUIDED, epoch), s, gen)
        else:
            mean = _epoch(net, opt, points, ls, gen)
        history.append({"epoch": epoch + 1, "loss": mean[0], "residual": mean[1], "data": mean[2], "origin": mean[3],
                        "decrease": mean[4]} | ({"guided_decrease": mean[5]} if len(mean) > 5 else {})
                       | {(k if k in ("w2", "core") else f"counterexamples_{k}"): v for k, v in found.items()})
        times["epochs_s"].append(time.perf_counter() - te)
        bar.set_postfix(loss=f"{mean[0]:.2e}", res=f"{mean[1]:.2e}", data=f"{mean[2]:.2e}", **found)
        if ckpt is not None:
            atomic_write(ckpt, lambda fh: torch.save({"net": net.state_dict(), "opt": opt.state_dict(), "gen": gen.get_state(),
                                "epoch": epoch + 1, "history": history, "times": times, "seed": seed, "added": added, "best": best,
                                "settings": dataclasses.asdict(s), "system": system.name}, fh))
        if callback is not None:
            callback(epoch + 1, history)
        if before_refinement is not None and epoch + 1 == s.epochs and s.refine_rounds + s.guided_rounds > 0:
            plain = copy.deepcopy(times) | {"total_s": data.time_s + sum(times["epochs_s"])}
            pinned(MLP.from_module(net, _metadata(system, unrefined(s), settings, seed, history, plain))
                   ).save(before_refinement)
    bar.close()
    kept = {}
    if s.guided_rounds:  # keep the network whose certified core is largest: the last one's is counted here
        te = time.perf_counter()
        lv, core, _ = guided_level(system, net, s, quad or quadratic_certificate(system))
        if best["core"] > core:
            net.load_state_dict(best["net"])
        kept = {"guided_kept": best["epochs"] if best["core"] > core else total_epochs,
                "guided_core": max(best["core"], core), "guided_last_core": core, "guided_last_w2": lv.w2}
        times["guided_last_s"] = time.perf_counter() - te
    times["total_s"] = data.time_s + sum(times["epochs_s"]) + times.get("guided_last_s", 0.0)  # a resumed run's too
    mlp = pinned(MLP.from_module(net, _metadata(system, s, settings, seed, history, times) | kept))
    if out is not None:
        mlp.save(out)
        ckpt.unlink(missing_ok=True)
    return mlp


def pinned(mlp: MLP) -> MLP:
    """`mlp` with W_N(0) subtracted from its last bias, so that W_N(0) = 0 (up to float64
    rounding) as Zubov's W(0) = 0; the loss's W_N(0)^2 term makes it only nearly so, the less
    the fewer the steps. A constant shift moves every level of a certificate by that constant
    and changes no certified region ((a)-(c) and (s) compare W_N with levels, and the decrease
    is a difference). The metadata records the shift as `origin_shift`."""
    w0 = mlp.point(np.zeros(mlp.n))
    return MLP(mlp.weights, (*mlp.biases[:-1], mlp.biases[-1] - w0), mlp.metadata | {"origin_shift": w0})


def _metadata(system: System, s: Settings, settings: Settings, seed: int, history: list, times: dict) -> dict:
    """What a model file records of its training: `s` the resolved settings, `settings` as given."""
    theta = {"disturbances": [[str(k), lo, hi] for k, lo, hi in system.disturbances]} if system.disturbances else {}
    return theta | {"system": system.name, "settings": dataclasses.asdict(s), "seed": seed, "history": list(history),
            "wall_time_s": times["total_s"], "times": times, "mu": s.mu, "alpha_scale": s.alpha_scale,
            "alpha_scale_auto": settings.alpha_scale == "auto", "alpha": s.mu * s.alpha_scale,
            "versions": {"safedoa": _version(), "torch": torch.__version__, "numpy": np.__version__,
                         "python": platform.python_version()}, "kernels": kernels.state(),
            "machine": f"{platform.machine()} {os.cpu_count()} cpus, torch threads {torch.get_num_threads()}"}


def _version():
    from .. import __version__

    return __version__


# ---- how good is a trained W_N -----------------------------------------------------------

LEVELS = (0.5, 0.7, 0.8, 0.9, 0.95, 0.99)
THETA_GRID = 11  # values of each disturbance over which `evaluate` takes the robust residual's sup


def iou(a: np.ndarray, b: np.ndarray) -> float:
    union = np.logical_or(a, b).sum()
    return float(np.logical_and(a, b).sum() / union) if union else 1.0


def evaluate(system: System, mlp: MLP, settings: Settings | None = None, grid: int = 201,
             doa=None, progress: bool = False) -> dict:
    """Zubov residual (mean |r|, max |r|) on a grid over X, the error against the simulated
    targets W_hat there, the IoU of {W_N < level} with the true safe DOA for `LEVELS` and for
    the best level, and W_N(0). The scale of alpha is the model's (its recorded settings)
    unless `settings` sets one. `doa` (a `values.GridDOA` on the same grid) saves simulating.
    With disturbances: the robust Zubov residual, its sup over a grid of `theta_grid` values
    of each disturbance (end points included: the vertices), the targets of the adversaries
    and, for the DOA, the outer estimate of the robust one (`robust.outer_grid`)."""
    from ..truth.robust import outer_grid, theta_grid
    from ..truth.values import safe_doa_grid

    recorded = Settings.of(mlp.metadata.get("settings"))  # the scale of alpha the model was trained with
    if settings is None or settings.alpha_scale == "auto":
        settings = recorded or settings or settings_for(system)
    s = resolve(system, settings, mlp.metadata.get("seed", 0))
    t0 = time.perf_counter()
    x = torch.from_numpy(grid_points(grid_axes(system, grid)))
    vf = value_functions(system, s)
    net = mlp.module()
    with torch.no_grad():
        thetas = torch.from_numpy(theta_grid(system, THETA_GRID)) if system.disturbances else theta_set(system, s)
        r = zubov_residual(net, x, images(system, x, thetas), vf.xi(x)).abs().numpy()
        w = net(x)[:, 0].numpy()
    if doa is None and system.disturbances:
        doa = outer_grid(system, grid, progress=progress)
    elif doa is None:
        doa = safe_doa_grid(ValueFunctions(system), grid, progress=progress)
    inside = doa.inside.ravel()
    w_hat = data_targets(system, s, x).numpy()
    ious = {str(lv): iou(w < lv, inside) for lv in LEVELS}
    sweep = np.linspace(0.01, 0.999, 400)
    scores = [iou(w < lv, inside) for lv in sweep]
    k = int(np.argmax(scores))
    return {"system": system.name, "grid": grid, "residual_mean": float(r.mean()), "residual_max": float(r.max()),
            "data_rmse": float(np.sqrt(np.mean((w - w_hat) ** 2))), "data_max": float(np.max(np.abs(w - w_hat))),
            "iou": ious, "best_level": float(sweep[k]), "best_iou": float(scores[k]),
            "W0": float(mlp.point(np.zeros(system.n))), "alpha": s.mu * s.alpha_scale,
            "true_doa_area": doa.area, "time_s": time.perf_counter() - t0}


def cached_model(system: System, settings: Settings, seed: int = 0, folder="artifacts",
                 progress: bool = False) -> tuple[MLP, Path]:
    """Train once and reuse: the model for (system, settings, seed) under `folder`, named by
    a hash of the three and of the library's code (`fileio.code_version`), trained if it is
    not there yet. Returns (network, file). Training
    with refinement rounds also stores the network before them, under the name of
    `refine_rounds=0` (the same network: `train`), so that asking for it trains nothing."""
    path = _cache_path(system, settings, seed, folder)
    if path.is_file():
        from ..enclosures.network import load_model

        return load_model(path, system.n), path
    refined = settings.refine_rounds + settings.guided_rounds > 0
    plain = _cache_path(system, unrefined(settings), seed, folder) if refined else None
    return train(system, settings, seed=seed, out=path, progress=progress,
                 before_refinement=plain if plain is not None and not plain.is_file() else None), path


def _cache_path(system: System, settings: Settings, seed: int, folder) -> Path:
    import hashlib

    from ..base.fileio import code_version

    key = json.dumps({"system": system.name, "settings": dataclasses.asdict(settings), "seed": seed,
                      "code": code_version()}, sort_keys=True)
    return Path(folder) / f"{system.name}-{hashlib.sha256(key.encode()).hexdigest()[:12]}.npz"
