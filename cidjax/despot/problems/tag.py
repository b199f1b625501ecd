"""Tag (Pineau, Gordon and Thrun, "Point-based value iteration", IJCAI 2003), as in the
DESPOT examples (examples/cpp_models/tag).

The 29-cell map: a 10 x 2 corridor (rows 3-4 of the map below) with a 3 x 3 room on
columns 5-7 above it::

    #####...##
    #####...##
    #####...##
    ..........
    ..........

The robot knows its own cell and chooses NORTH (0), EAST (1), SOUTH (2), WEST (3) (-1
each; moving into a wall stays put) or TAG (4): +10 and the episode ends when the opponent
is in the robot's cell, -10 otherwise. The opponent moves away from the robot: along x with
probability 0.4 away (0.2 each way when in the same column), along y likewise, and stays
with probability 0.2 (moves into walls stay put); it moves from the positions before the
robot's move. Observation key: the robot's cell (0..28), or 29 when the robot and the
opponent share a cell after the step. gamma = 0.95. Start: both uniform over the cells.

State: int32[3] (robot cell, opponent cell, last action; the last action is observable
memory for the default policy). Upper bound: DESPOT's default "SP": with d the shortest-path
distance, -(1 - gamma^d) / (1 - gamma) + 10 gamma^d. Lower bound (DESPOT's default for
Tag, "MODE-MDP", its ModeStatePolicy): a belief-level policy that gives all of a node's
scenarios the action of the fully observable MDP's optimal policy (value iteration) at the
set's most likely state, step after step (`Model.belief_policy`). Problem "tag-shr" uses
DESPOT's "SHR" (smart history-based rollout) instead, per scenario: TAG right after seeing
the opponent, else a random move that neither hits a wall nor doubles back.
"""

from __future__ import annotations

import collections
import functools

import jax
import jax.numpy as jnp
import numpy as np

from cidjax.despot.base import Model, StepOutput, ignore_params, mode_state_policy
from cidjax.despot.belief import ParticleBelief
from cidjax.despot.problems.problem import Problem

NORTH, EAST, SOUTH, WEST, TAG = 0, 1, 2, 3, 4
DISCOUNT = 0.95
TAG_REWARD = 10.0
MAP = ("#####...##", "#####...##", "#####...##", "..........", "..........")
DIRECTIONS = ((0, 1), (1, 0), (0, -1), (-1, 0))  # DESPOT's Compass: N, E, S, W


def floor_cells() -> list[tuple[int, int]]:
    """The 29 free cells as (x, y), y counted from the top row of MAP (as DESPOT reads it)."""
    return [(x, y) for y, row in enumerate(MAP) for x, c in enumerate(row) if c != "#"]


class _Tag:
    def __init__(self):
        cells = floor_cells()
        self.cells = cells
        self.num_cells = len(cells)
        index = {c: i for i, c in enumerate(cells)}
        nc = self.num_cells

        def moved(i, d):
            x, y = cells[i]
            c = (x + d[0], y + d[1])
            return index.get(c, i)

        move = np.array([[moved(i, d) for d in DIRECTIONS] + [i] for i in range(nc)], np.int32)
        dist = np.zeros((nc, nc), np.int32)
        for s in range(nc):
            seen = {s: 0}
            queue = collections.deque([s])
            while queue:
                u = queue.popleft()
                for d in range(4):
                    v = int(move[u, d])
                    if v not in seen:
                        seen[v] = seen[u] + 1
                        queue.append(v)
            for v, dv in seen.items():
                dist[s, v] = dv
        # Opponent transition: 5 (cell, prob) entries per (robot, opponent).
        opp_next = np.zeros((nc, nc, 5), np.int32)
        opp_prob = np.zeros((nc, nc, 5), np.float32)
        for r in range(nc):
            rx, ry = cells[r]
            for o in range(nc):
                ox, oy = cells[o]

                def at(x, y, o=o):
                    return index.get((x, y), o)

                if ox == rx:
                    entries = [(at(ox + 1, oy), 0.2), (at(ox - 1, oy), 0.2)]
                else:
                    dx = 1 if ox > rx else -1
                    entries = [(at(ox + dx, oy), 0.4)]
                if oy == ry:
                    entries += [(at(ox, oy + 1), 0.2), (at(ox, oy - 1), 0.2)]
                else:
                    dy = 1 if oy > ry else -1
                    entries += [(at(ox, oy + dy), 0.4)]
                entries = [e for e in entries if e[1] > 0] + [(o, 0.2)]
                entries += [(o, 0.0)] * (5 - len(entries))
                opp_next[r, o] = [e[0] for e in entries]
                opp_prob[r, o] = [e[1] for e in entries]
        self.move = jnp.asarray(move)
        self.dist = jnp.asarray(dist)
        self.opp_next = jnp.asarray(opp_next)
        self.opp_cdf = jnp.asarray(np.cumsum(opp_prob, axis=-1))
        inside = np.array([[move[i, d] != i for d in range(4)] for i in range(nc)], bool)
        self.inside = jnp.asarray(inside)
        # Fast tables (XLA:CPU gathers dominate a step's cost; these are exact rewrites):
        # every cumulative probability is one of a few float32 values T_1 < ... (multiples
        # of 0.2), so `sum(cdf < u)` only depends on f = #{j: T_j < u}, and the opponent's
        # next cell is one lookup of (robot, opponent, f).
        cdf = np.cumsum(opp_prob, axis=-1, dtype=np.float32)
        levels = np.unique(cdf)
        choice = np.minimum((cdf[:, :, None, :] <= levels[None, None, :, None]).sum(-1), 4)
        lookup = np.take_along_axis(opp_next, choice, axis=-1)  # [nc, nc, L]
        self.opp_levels = jnp.asarray(levels[:-1])
        # f = 0: no cdf entry is below u (choice 0); f >= 1: the entries <= T_f.
        self.opp_fast = jnp.asarray(
            np.concatenate([opp_next[..., :1], lookup[..., :-1]], axis=-1).reshape(-1)
        )  # index (robot * nc + opponent) * L + f, f = 0 .. L - 1
        self.opp_stride = len(levels)
        # The default policy's allowed moves per (cell, last action + 1): count in bits
        # 0-3, the allowed moves in order in bits 4-6, 7-9, 10-12, 13-15.
        packed = np.zeros((nc, 6), np.int32)
        opposite = [SOUTH, WEST, NORTH, EAST, -1]
        for cell in range(nc):
            for last in range(-1, 5):
                opp_dir = opposite[min(max(last, 0), 4)]
                ok = [d for d in range(4) if inside[cell, d] and d != opp_dir]
                if not ok:
                    ok = [d for d in range(4) if inside[cell, d]]
                word = len(ok)
                for j, d in enumerate(ok):
                    word |= d << (4 + 3 * j)
                packed[cell, last + 1] = word
        self.policy_moves = jnp.asarray(packed.reshape(-1))
        # The fully observable MDP's optimal policy (DESPOT's ComputeOptimalPolicyUsingVI),
        # for the mode-of-belief lower bound: index robot * nc + opponent.
        self.mdp_value, mdp_action = mdp_value_iteration(move, opp_next, opp_prob)
        self.mdp_action = jnp.asarray(mdp_action.reshape(-1))

    def step(self, s, action, random):
        u = random[0]
        rob, opp = s[0], s[1]
        same = rob == opp
        is_tag = action == TAG
        reward = jnp.where(is_tag, jnp.where(same, TAG_REWARD, -TAG_REWARD), -1.0)
        terminal = is_tag & same
        level = jnp.sum(self.opp_levels < u).astype(jnp.int32)
        nopp = self.opp_fast[(rob * self.num_cells + opp) * self.opp_stride + level]
        nrob = self.move[rob, jnp.clip(action, 0, 4)]
        obs = jnp.where(nrob == nopp, self.num_cells, nrob).astype(jnp.int32)
        nxt = jnp.stack([nrob, nopp, action.astype(jnp.int32)]).astype(jnp.int32)
        return StepOutput(nxt, reward.astype(jnp.float32), obs, terminal)

    def upper_bound(self, s):
        d = self.dist[s[0], s[1]].astype(jnp.float32)
        g = DISCOUNT**d
        return (-(1.0 - g) / (1.0 - DISCOUNT) + TAG_REWARD * g).astype(jnp.float32)

    def default_policy(self, s, last_obs, random):
        rob, last = s[0], s[2]
        # The allowed moves: not into a wall and not back where it came from (unless
        # that leaves none), read from one packed word (see __init__).
        word = self.policy_moves[rob * 6 + jnp.clip(last, -1, 4) + 1]
        count = word & 15
        # A uniform pick among the allowed moves with the policy's own uniform random[1].
        rank = jnp.floor(random[1] * count.astype(jnp.float32)).astype(jnp.int32)
        move = (word >> (4 + 3 * rank)) & 7
        return jnp.where(last_obs == self.num_cells, TAG, move).astype(jnp.int32)

    def mode_mdp_policy(self, states, weights, sets, last_obs, num_sets):
        """DESPOT's Tag default lower bound (MODE-MDP, a `BeliefPolicyFn`).

        DESPOT's rollout (DefaultPolicy::Simulate) splits a node's particles by observation
        at each step and gives each part the MDP action of its most likely state. Here:
        the entries that just saw the opponent (last_obs == SAME) all have it in their cell,
        so their mode action is TAG (tested), which ends them; the others of a set share
        the robot cell (observed, moved by the shared actions) and so one part, whose mode
        over the opponent's cell is the mode over (robot, opponent)."""
        seen = last_obs == self.num_cells
        weights = jnp.where(seen, 0.0, weights)
        act = self._mode_policy(None, states, weights, sets, last_obs, num_sets)
        return jnp.where(seen, TAG, act).astype(jnp.int32)

    @functools.cached_property
    def _mode_policy(self):
        nc = self.num_cells
        return mode_state_policy(
            ignore_params(lambda s: s[1]),
            nc,
            ignore_params(lambda s: self.mdp_action[s[0] * nc + s[1]]),
        )

    def initial_belief(self, rob: jax.Array, num_particles: int) -> ParticleBelief:
        opp = jnp.arange(num_particles, dtype=jnp.int32) % self.num_cells
        states = jnp.stack(
            [jnp.broadcast_to(rob, opp.shape), opp, jnp.full_like(opp, -1)], axis=1
        ).astype(jnp.int32)
        return ParticleBelief(states, jnp.full((num_particles,), 1.0 / num_particles, jnp.float32))


def mdp_value_iteration(
    move: np.ndarray, opp_next: np.ndarray, opp_prob: np.ndarray, tol: float = 1e-10
) -> tuple[np.ndarray, np.ndarray]:
    """Value iteration of Tag's fully observable MDP over (robot, opponent) cells.

    Returns (values f64[nc, nc], actions int32[nc, nc]): the first action with the best
    value (DESPOT's strict >). TAG in a shared cell ends the episode with +10.
    """
    nc = move.shape[0]
    rob = np.arange(nc)[:, None]
    opp = np.arange(nc)[None, :]
    same = rob == opp
    v = np.zeros((nc, nc))
    for _ in range(10000):
        # The opponent's move from (robot, opponent) before the robot's: E[v(r', o')].
        q = np.empty((5, nc, nc))
        for a in range(5):
            nrob = move[:, a]  # [nc]
            cont = (opp_prob * v[nrob[:, None, None], opp_next]).sum(-1)
            if a == TAG:
                q[a] = np.where(same, TAG_REWARD, -TAG_REWARD + DISCOUNT * cont)
            else:
                q[a] = -1.0 + DISCOUNT * cont
        new = q.max(0)
        delta = np.max(np.abs(new - v))
        v = new
        if delta < tol:
            break
    return v, np.argmax(q, axis=0).astype(np.int32)


@functools.lru_cache(maxsize=1)
def _tag_instance() -> _Tag:
    return _Tag()


DEFAULT_POLICIES = ("mode-mdp", "shr")
"""Tag's lower bounds: "mode-mdp" (DESPOT's default for Tag: `_Tag.mode_mdp_policy`, a
belief-level policy) and "shr" (the per-scenario history policy `_Tag.default_policy`)."""


@functools.lru_cache(maxsize=4)
def tag_model(default: str = "mode-mdp") -> Model:
    """The Tag model (cached) with the default policy `default` (one of DEFAULT_POLICIES)."""
    if default not in DEFAULT_POLICIES:
        raise ValueError(f"Tag default policy must be one of {DEFAULT_POLICIES}, got {default!r}")
    t = _tag_instance()
    mode = default == "mode-mdp"
    return Model(
        num_actions=5,
        discount=DISCOUNT,
        step=ignore_params(t.step),
        upper_bound=ignore_params(t.upper_bound),
        default_policy=None if mode else ignore_params(t.default_policy),
        belief_policy=ignore_params(t.mode_mdp_policy) if mode else None,
        num_random=2,
        name="tag" if mode else "tag-shr",
    )


@functools.lru_cache(maxsize=4)
def tag(max_steps: int = 90, num_particles: int = 2900, default: str = "mode-mdp") -> Problem:
    """Tag as a benchmark problem (`default`: the lower bound, see DEFAULT_POLICIES).

    The true start state draws robot and opponent cells uniformly; the belief knows the
    robot's cell (read from the true state: it is observed) and spreads `num_particles`
    particles evenly over the opponent's cells; a particle filter with resampling at
    ESS < 0.5 P tracks it.
    """
    t = _tag_instance()
    model = tag_model(default)

    def sample_state(key):
        k1, k2 = jax.random.split(key)
        rob = jax.random.randint(k1, (), 0, t.num_cells, dtype=jnp.int32)
        opp = jax.random.randint(k2, (), 0, t.num_cells, dtype=jnp.int32)
        return jnp.stack([rob, opp, jnp.int32(-1)])

    def initial_belief(true_state):
        return t.initial_belief(true_state[0], num_particles)

    return Problem(
        name=model.name,
        model=model,
        initial_belief=initial_belief,
        sample_state=sample_state,
        max_steps=max_steps,
        resample_threshold=0.5,
    )
