"""An independent DESPOT for the tests: a pointer tree in plain Python, step by step as the
C++ DESPOT (Ye et al., JAIR 2017; AdaCompNUS/despot, src/solver/despot.cpp) runs it, on
the scenarios and random numbers of a cidjax search, with DESPOT's regularisation
(ExploitBlockers / FindBlocker) when lambda = `pruning_constant` > 0.

The model's callbacks are the only shared code: every scenario step calls `model.step`
(jitted over all K scenarios at once, one compiled shape) with the random number of
(scenario, depth) that the cidjax search drew.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from cidjax.despot.problems.tag import DISCOUNT


def despot_mode(entries, idx, weights):
    """DESPOT's ModeStatePolicy::Action: walk the entries in order, keep the entry at which
    its index's running weight first exceeds the largest so far."""
    probs: dict[int, float] = {}
    best, mode = 0.0, None
    for i in entries:
        probs[idx[i]] = probs.get(idx[i], 0.0) + float(weights[i])
        if probs[idx[i]] > best:
            best, mode = probs[idx[i]], i
    return mode


@dataclasses.dataclass
class VNode:
    members: np.ndarray  # scenario indices
    states: np.ndarray  # [K, ...] the scenarios' states at this node (members valid)
    depth: int
    obs: int
    parent: QNode | None
    weight: float
    lower: float = 0.0
    upper: float = 0.0
    util: float = 0.0
    default: float = 0.0
    children: list[QNode] | None = None


@dataclasses.dataclass
class QNode:
    action: int
    parent: VNode
    step_reward: float
    children: dict[int, VNode]
    lower: float = 0.0
    upper: float = 0.0
    util: float = 0.0


class ReferenceDespot:
    """DESPOT over given scenarios: `run(num_trials)` then read `root` / `q_bounds()`.

    rollout(states, weights, members, depth, last_obs) -> undiscounted value of the
    default policy from `depth` (the caller's model-specific reference rollout).
    """

    def __init__(
        self, model, params, states, weights, randoms, rollout, root_obs=-1, model_params=None
    ):
        self.model, self.params, self.randoms, self.rollout = model, params, randoms, rollout
        self.gamma = float(model.discount if params.discount is None else params.discount)
        self.weights = np.asarray(weights, np.float64) / np.sum(np.asarray(weights, np.float64))
        step = jax.vmap(model.step, in_axes=(None, 0, None, 0))
        self._step = jax.jit(lambda *a: step(model_params, *a))
        ub = jax.vmap(model.upper_bound, in_axes=(None, 0))
        self._ub = jax.jit(lambda s: ub(model_params, s))
        self.num_nodes = 1
        self.num_trials = 0
        self.num_blocked = 0  # ExploitBlockers' prunings (lambda > 0)
        members = np.flatnonzero(self.weights > 0)
        states = np.asarray(states)
        self.root = VNode(members, states, 0, root_obs, None, float(self.weights[members].sum()))
        self._init_bounds(self.root)

    # DESPOT::InitBounds
    def _init_bounds(self, v: VNode) -> None:
        disc = self.gamma**v.depth
        lb = self.rollout(v.states.copy(), self.weights, v.members, v.depth, v.obs)
        ub_all = np.asarray(self._ub(jnp.asarray(v.states)), np.float64)
        ub = float(np.sum(ub_all[v.members] * self.weights[v.members]))
        v.lower = v.default = disc * lb
        v.util = disc * ub
        v.upper = v.util - self.params.pruning_constant
        if v.upper < v.lower or v.depth == self.params.max_depth - 1:
            v.upper = v.lower

    # DESPOT::Expand(VNode) and Expand(QNode): every action, children by observation.
    def _expand(self, v: VNode) -> None:
        v.children = []
        d = v.depth
        for a in range(self.model.num_actions):
            out = jax.device_get(
                self._step(jnp.asarray(v.states), jnp.int32(a), jnp.asarray(self.randoms[:, d]))
            )
            rewards = np.asarray(out.reward, np.float64)
            step_reward = self.gamma**d * float(
                np.sum(rewards[v.members] * self.weights[v.members])
            )
            step_reward -= self.params.pruning_constant
            parts: dict[int, list[int]] = {}
            for i in v.members:
                if not bool(out.terminal[i]):
                    parts.setdefault(int(out.obs[i]), []).append(int(i))
            q = QNode(a, v, step_reward, {})
            q.lower = q.upper = step_reward
            for obs in sorted(parts):
                members = np.asarray(parts[obs])
                child = VNode(
                    members,
                    np.asarray(out.state),
                    d + 1,
                    obs,
                    q,
                    float(self.weights[members].sum()),
                )
                self._init_bounds(child)
                q.children[obs] = child
                q.lower += child.lower
                q.upper += child.upper
                self.num_nodes += 1
            q.util = q.upper + self.params.pruning_constant
            v.children.append(q)

    def _weu(self, v: VNode) -> float:
        return (v.upper - v.lower) - self.params.xi * v.weight * (self.root.upper - self.root.lower)

    # DESPOT::Update(VNode), Update(QNode), Backup
    @staticmethod
    def _update_v(v: VNode) -> None:
        if v.children is None:
            return
        lower = max([v.default] + [q.lower for q in v.children])
        upper = max([v.default] + [q.upper for q in v.children])
        util = max(q.util for q in v.children)
        v.lower = max(v.lower, lower)
        v.upper = min(v.upper, upper)
        v.util = min(v.util, util)

    def _update_q(self, q: QNode) -> None:
        lower = q.step_reward + sum(c.lower for c in q.children.values())
        upper = q.step_reward + sum(c.upper for c in q.children.values())
        util = q.step_reward + self.params.pruning_constant
        util += sum(c.util for c in q.children.values())
        q.lower = max(q.lower, lower)
        q.upper = min(q.upper, upper)
        q.util = min(q.util, util)

    def _backup(self, v: VNode) -> None:
        while True:
            self._update_v(v)
            q = v.parent
            if q is None:
                return
            self._update_q(q)
            v = q.parent

    # DESPOT::FindBlocker: the first belief node up the path whose regularised utility
    # bound is no better than its default policy.
    def _find_blocker(self, v: VNode) -> VNode | None:
        cur, count = v, 1
        while cur is not None:
            if cur.util - count * self.params.pruning_constant <= cur.default:
                return cur
            count += 1
            cur = None if cur.parent is None else cur.parent.parent
        return None

    # DESPOT::ExploitBlockers: prune (bounds := default value) what a blocker dominates.
    def _exploit_blockers(self, v: VNode) -> None:
        if self.params.pruning_constant <= 0:
            return
        cur = v
        while cur is not None:
            blocker = self._find_blocker(cur)
            if blocker is None:
                return
            if cur.parent is None or blocker is cur:
                pruned = [cur]
            else:
                pruned = list(cur.parent.children.values())
            for node in pruned:
                node.lower = node.upper = node.util = node.default
            self.num_blocked += 1
            self._backup(cur)
            cur = None if cur.parent is None else cur.parent.parent

    # DESPOT::Trial
    def _trial(self) -> VNode:
        cur = self.root
        while True:
            self._exploit_blockers(cur)
            if cur.upper - cur.lower <= 0:
                break
            if cur.children is None:
                self._expand(cur)
            best = -math.inf
            for q in cur.children:  # SelectBestUpperBoundNode: first maximum
                if q.upper > best:
                    best, q_star = q.upper, q
            v_star, weu_star = None, -math.inf
            for obs in sorted(q_star.children):  # SelectBestWEUNode: last maximum
                child = q_star.children[obs]
                weu = self._weu(child)
                if weu >= weu_star:
                    weu_star, v_star = weu, child
            if v_star is None:
                break
            cur = v_star
            if not (cur.depth < self.params.max_depth and self._weu(cur) > 0):
                break
        return cur

    def run(self, num_trials: int) -> None:
        while self.num_trials < num_trials and self.root.upper - self.root.lower > 1e-6:
            self.num_trials += 1
            self._backup(self._trial())

    def q_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(q_lower, q_upper) of the root's actions."""
        return (
            np.array([q.lower for q in self.root.children]),
            np.array([q.upper for q in self.root.children]),
        )


def per_scenario_rollout(model, params, randoms, model_params=None):
    """The rollout of a per-scenario default policy (`model.default_policy`): each member
    runs on its own random stream until it ends, the stream ends (depth D) or
    `max_policy_sim_len` steps; returns the weighted undiscounted value from `depth`."""
    gamma = float(model.discount if params.discount is None else params.discount)
    step_all = jax.vmap(model.step, in_axes=(None, 0, 0, 0))
    policy_all = jax.vmap(model.default_policy, in_axes=(None, 0, 0, 0))
    step = jax.jit(lambda *a: step_all(model_params, *a))
    policy = jax.jit(lambda *a: policy_all(model_params, *a))

    def rollout(states, weights, members, depth, last_obs):
        k = len(weights)
        alive = np.zeros(k, bool)
        alive[members] = True
        obs = np.full(k, last_obs, np.int32)
        value = np.zeros(k)
        stop = min(params.max_depth, depth + params.max_policy_sim_len)
        for t in range(depth, stop):
            if not alive.any():
                break
            r = jnp.asarray(randoms[:, t])
            act = policy(jnp.asarray(states), jnp.asarray(obs), r)
            out = jax.device_get(step(jnp.asarray(states), act, r))
            value += np.where(alive, gamma ** (t - depth) * np.asarray(out.reward, np.float64), 0)
            alive &= ~np.asarray(out.terminal)
            states = np.asarray(out.state)
            obs = np.asarray(out.obs, np.int32)
        return float(np.sum(value[members] * weights[members]))

    return rollout


@functools.lru_cache(maxsize=4)
def _vmapped_step(t):
    """Tag's step over all K scenarios, compiled once per instance."""
    return jax.jit(jax.vmap(t.step))


def tag_mode_mdp_simulate(t, states, weights, randoms, depth, stop):
    """DESPOT's DefaultPolicy::Simulate with ModeStatePolicy(MDP): recursive, the particles
    split by observation at each step, each part takes the MDP action of its mode state
    (index robot * 29 + opponent, DESPOT's running-maximum mode). Returns the weighted
    undiscounted value from `depth` to `stop`."""
    mdp = np.asarray(t.mdp_action)
    step = _vmapped_step(t)
    nc = t.num_cells

    def simulate(members, d):
        if d >= stop or len(members) == 0:
            return 0.0
        index = {int(i): int(states[i][0]) * nc + int(states[i][1]) for i in members}
        mode = despot_mode(members, index, weights)
        action = int(mdp[index[mode]])
        # Step all K states (one compiled shape) and keep the members' results.
        out = jax.device_get(
            step(jnp.asarray(states), jnp.full((len(states),), action, jnp.int32), randoms[:, d])
        )
        value = float(np.sum(np.asarray(out.reward, np.float64)[members] * weights[members]))
        parts: dict[int, list[int]] = {}
        for i in members:
            states[i] = np.asarray(out.state[i])
            if not bool(out.terminal[i]):
                parts.setdefault(int(out.obs[i]), []).append(i)
        return value + DISCOUNT * sum(simulate(np.asarray(p), d + 1) for p in parts.values())

    members = np.flatnonzero(weights > 0)
    return simulate(members, depth)
