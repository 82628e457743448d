"""A plain-NumPy ABFQL learner and chase-ball environment: one learner, full tables.

Imports no JAX.

Written the way a researcher would write it from the paper and docs/design.md, with no
JAX and none of the trainer's tricks (no winner columns, no masks): the parity
tests check the JAX learner against it step by step, and the benchmark uses it
as the speed baseline. Random numbers come in from the caller, so a test can feed
it exactly the numbers the JAX learner draws.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

F = np.float32


def params_dict(params):
    """A Params (unbatched) as nested Python floats, for the NumPy reference."""
    out = {f.name: float(getattr(params, f.name)) for f in dataclasses.fields(params)
           if f.name != "env"}
    out["env"] = {f.name: (bool(getattr(params.env, f.name)) if f.name == "camera"
                           else float(getattr(params.env, f.name)))
                  for f in dataclasses.fields(params.env)}
    return out


PAPER_POSES = ((50.0, 110.0, math.radians(-30.0)), (30.0, 140.0, math.radians(40.0)))


def wrap(a):
    return a - F(2 * np.pi) * np.ceil((a - F(np.pi)) / F(2 * np.pi))


def memberships(x, centers, shape="triangle", plateau=0.2):
    c = np.asarray(centers, F)
    if shape == "gaussian":
        gaps = np.diff(c)
        sig = F(0.5) * np.concatenate([gaps[:1], np.minimum(gaps[:-1], gaps[1:]), gaps[-1:]])
        g = np.exp(F(-0.5) * ((np.clip(F(x), c[0], c[-1]) - c) / sig) ** 2)
        g[g < 1e-6] = 0.0
        return g / g.sum()
    mu = np.zeros(len(c), F)
    x = F(x)
    for j in range(len(c)):           # set j: rising from c[j-1], falling to c[j+1]
        rise = F(1.0)
        fall = F(1.0)
        if j > 0:
            lo, hi = c[j - 1], c[j]
            if shape == "trapezoid":
                lo, hi = lo + F(plateau) * (hi - lo), hi - F(plateau) * (hi - lo)
            rise = np.clip((x - lo) / (hi - lo), F(0), F(1))
        if j < len(c) - 1:
            lo, hi = c[j], c[j + 1]
            if shape == "trapezoid":
                lo, hi = lo + F(plateau) * (hi - lo), hi - F(plateau) * (hi - lo)
            fall = F(1) - np.clip((x - lo) / (hi - lo), F(0), F(1))
        mu[j] = min(rise, fall)
    return mu


def firing(obs, cfg):
    mus = [memberships(obs[i], cfg.centers[i], cfg.membership, cfg.plateau) for i in range(3)]
    nd, nb, ng = (len(m) for m in mus)
    delta = np.zeros(nd * nb * ng, F)
    for i in range(nd):
        for j in range(nb):
            for k in range(ng):
                vals = (mus[0][i], mus[1][j], mus[2][k])
                delta[(i * nb + j) * ng + k] = (vals[0] * vals[1] * vals[2]
                                                if cfg.tnorm == "product" else min(vals))
    delta[delta < np.finfo(F).tiny] = 0.0  # subnormal strengths count as 0 (as fqjax)
    s = delta.sum()
    return delta / s if s > 0 else np.full_like(delta, 1.0 / len(delta))


class Env:
    """NumPy chase-ball, same equations as fqjax_envs.chase_ball."""

    def __init__(self, p):
        self.p = p  # dict of env numbers

    def commands(self):
        p = self.p
        v = np.array([p["v_forward"], p["v_diagonal"], p["v_diagonal"], 0, 0, 0], F)
        w = np.array([0, p["w_diagonal"], -p["w_diagonal"], p["w_turn"], -p["w_turn"], 0], F)
        return v, w

    def rel(self, pose):
        p = self.p
        x, y, h = pose
        d = np.sqrt(F(p["ball_x"] - x) ** 2 + F(p["ball_y"] - y) ** 2)
        tb = wrap(F(math.atan2(F(p["ball_y"] - y), F(p["ball_x"] - x))) - h)
        tg = wrap(F(math.atan2(F(p["goal_y"] - y), F(p["goal_x"] - x))) - h)
        ux, uy = p["goal_x"] - p["ball_x"], p["goal_y"] - p["ball_y"]
        un = max(math.hypot(ux, uy), 1e-6)
        px, py = p["ball_x"] - p["behind_offset"] * ux / un, p["ball_y"] - p["behind_offset"] * uy / un
        dstar = np.sqrt(F(px - x) ** 2 + F(py - y) ** 2)
        return np.array([d, tb, tg], F), F(dstar)

    def read(self, value, n3, scale):
        p = self.p
        d = value[0] * (1 + p["sense_noise_d"] * scale[0] * n3[0])
        tb = value[1] + p["sense_noise_angle"] * scale[1] * n3[1]
        tg = value[2] + p["sense_noise_angle"] * scale[2] * n3[2]
        return np.array([max(d, 0.0), wrap(F(tb)), wrap(F(tg))], F)

    def reset(self, pose, n3):
        self.pose = np.asarray(pose, F)
        rel, self.d0 = self.rel(self.pose)
        obs = self.read(rel, n3, np.ones(3, F))
        self.memory, self.unseen, self.t = obs, np.zeros(2, int), 0
        self.success = False
        return obs

    def step_velocity(self, v, w, noise):
        p = self.p
        x, y, h = self.pose
        moving = 1.0 if (v != 0 or w != 0) else 0.0
        speed = v * (1 + p["motion_noise"] * noise[0])
        dh = w * p["dt"] + moving * p["heading_noise"] * noise[1]
        hm = h + 0.5 * dh
        x = np.clip(x + speed * p["dt"] * np.cos(F(hm)), 0, p["field_width"])
        y = np.clip(y + speed * p["dt"] * np.sin(F(hm)), 0, p["field_height"])
        old_rel, old_dstar = self.rel(self.pose)
        self.pose = np.array([x, y, wrap(F(h + dh))], F)
        rel, dstar = self.rel(self.pose)
        seen = np.array([abs(rel[1]) <= p["fov"], abs(rel[2]) <= p["fov"]]) | (not p["camera"])
        self.unseen = np.where(seen, 0, self.unseen + 1)
        seen3 = np.array([seen[0], seen[0], seen[1]])
        unseen3 = np.array([self.unseen[0], self.unseen[0], self.unseen[1]], F)
        obs = self.read(np.where(seen3, rel, self.memory), noise[2:5],
                        1 + p["memory_noise_growth"] * unseen3)
        self.memory = np.where(seen3, obs, self.memory)
        self.t += 1
        terminal = rel[0] < p["d_near"]
        behind = abs(rel[1]) < p["behind_ball_angle"] and abs(wrap(rel[2] - rel[1])) < p["behind_goal_angle"]
        self.success = bool(terminal and behind)
        phi = lambda r, ds: -ds / 100.0 - 0.5 * abs(r[1]) / math.pi  # noqa: E731
        reward = phi(rel, dstar) - phi(old_rel, old_dstar) + p["success_bonus"] * self.success
        return obs, F(reward), bool(terminal)

    def step(self, command, noise):
        v, w = self.commands()
        return self.step_velocity(v[command], w[command], noise)

    def payoff(self, max_steps):
        _, dstar = self.rel(self.pose)
        if self.success:
            return 1 - 0.5 * self.t / max_steps
        return 0.5 * min(max(1 - dstar / max(self.d0, 1e-6), 0.0), 1.0)


def roulette(u, w):
    w = np.where(np.isfinite(w) & (w > 0), w, 0.0)
    if w.sum() <= 0:
        w = np.ones_like(w)
    cum = np.cumsum(w)
    for k in range(len(w)):
        if u * cum[-1] < cum[k]:
            return k
    return int(np.nonzero(w > 0)[0][-1])


class Learner:
    """One ABFQL learner with full f32[rules, actions] tables (design.md §1-3)."""

    def __init__(self, cfg, params, max_steps=100):
        self.cfg, self.p, self.T = cfg, params, max_steps
        M, K = cfg.num_rules, cfg.num_actions
        self.q = np.full((M, K), params["q_init"], F)
        self.dq = np.zeros((M, K), F)
        self.f = np.full((M, K), params["f_init"], F)
        self.fired = np.zeros(M, int)
        self.env = Env(params["env"])

    def select(self, u):
        """u: f32[3, rules] uniforms (roulette, mutation flip, mutation pick)."""
        p, K = self.p, self.cfg.num_actions
        w = np.zeros(self.cfg.num_rules, int)
        for m in range(self.cfg.num_rules):
            if self.cfg.selection in ("egreedy", "optimistic"):
                w[m] = int(np.argmax(self.q[m]))
                rate = p["epsilon"]
            else:
                fit = self.f[m]
                if self.cfg.selection == "xcs":
                    fit = fit * (self.q[m] - self.q[m].min() + p["xcs_eps"])
                w[m] = roulette(u[0, m], fit)
                rate = p["p_mut"]
            if u[1, m] < rate:
                w[m] = min(int(np.floor(u[2, m] * K)), K - 1)
        return w

    def kappa(self, x):
        p = self.p
        if x <= p["dq0"]:
            return p["eta"]
        if self.cfg.accuracy == "power":
            return p["eta"] * (x / p["dq0"]) ** (-p["nu"])
        return p["eta"] * math.exp(-p["nu"] * (x - p["dq0"]))  # Eq. (9)

    def action(self, phi, w):
        K = self.cfg.num_actions
        if self.cfg.inference == "max":
            return int(w[int(np.argmax(phi))])
        votes = np.zeros(K, F)
        for m in range(len(w)):
            votes[w[m]] += phi[m]
        return int(np.argmax(votes))

    def Q(self, phi, w):
        return F(sum(phi[m] * self.q[m, w[m]] for m in range(len(w))))  # Eq. (3)

    def trial(self, pose, u_ga, reset_noise, step_noise, u_step=None, record=None):
        """One trial; ``u_step`` f32[T, 3, rules] are the per-step GA uniforms."""
        cfg, p = self.cfg, self.p
        w = self.select(u_ga)
        first_w = w.copy()
        e = np.zeros_like(self.q)
        obs = self.env.reset(pose, reset_noise)
        phi = firing(obs, cfg)
        for t in range(self.T):
            if cfg.inference == "blend":
                v_all, w_all = self.env.commands()
                wts = np.zeros(cfg.num_actions, F)
                for m in range(len(w)):
                    wts[w[m]] += phi[m]
                a = -1
                obs, r, terminal = self.env.step_velocity(F((wts * v_all).sum()),
                                                          F((wts * w_all).sum()), step_noise[t])
            else:
                a = self.action(phi, w)
                obs, r, terminal = self.env.step(a, step_noise[t])
            phi2 = firing(obs, cfg)
            w2 = self.select(u_step[t]) if cfg.ga_period == "step" else w
            q_t = self.Q(phi, w)
            if cfg.target == "q":
                q_tp1 = F(sum(phi2[m] * self.q[m].max() for m in range(len(w))))
            else:
                q_tp1 = self.Q(phi2, w2)
            dQ = p["alpha"] * (r + p["gamma"] * (0.0 if terminal else q_tp1) - q_t)  # Eq. (12)
            e *= p["gamma"] * p["lambda_"]                                         # Eq. (6)
            for m in range(len(w)):
                active = phi[m] > p["phi_min"]
                if active:
                    self.fired[m] += 1
                credited = active and (cfg.credit == "all" or w[m] == a)
                if credited:
                    e[m, w[m]] = phi[m]
            self.q = np.clip(self.q + p["beta"] * dQ * e, -p["q_max"], p["q_max"])  # Eq. (7)
            for m in range(len(w)):
                if phi[m] > p["phi_min"] and (cfg.credit == "all" or w[m] == a):
                    share = dQ * phi[m]                                          # Eq. (5)
                    err = share if cfg.accuracy == "signed" else abs(share)
                    rate = p["chi"] * (phi[m] if cfg.fitness_update == "weighted" else 1.0)
                    k = w[m]
                    if cfg.dq_estimate == "latest":
                        self.dq[m, k] = share
                        x = err
                    else:   # XCS: accuracy from the averaged error
                        self.dq[m, k] += p["chi"] * (err - self.dq[m, k])
                        x = self.dq[m, k]
                    self.f[m, k] += rate * (self.kappa(x) - self.f[m, k])         # Eq. (10)
            if record is not None:
                record.append(dict(a=a, r=r, q=self.q.copy(), f=self.f.copy(), phi=phi.copy()))
            phi, w = phi2, w2
            if terminal:
                break
        self.winners = w
        return dict(payoff=self.env.payoff(self.T), success=self.env.success,
                    steps=self.env.t, winners=first_w)
