"""RockSample(n, k) (Smith and Simmons, "Heuristic search value iteration for POMDPs", UAI
2004), as in the DESPOT examples (examples/cpp_models/rock_sample, half efficiency 20).

An n x n grid with k rocks at fixed cells, each good or bad (uniform prior, independent).
The robot starts at (0, n // 2) (the standard instances' start cells), knows its position,
and chooses among NORTH (0), EAST (1), SOUTH (2), WEST (3), SAMPLE (4), CHECK_i (5 + i):

- moving off the east edge ends the episode with +10; bumping into any other wall: -100;
- SAMPLE on a rock: +10 if good (it becomes bad), -10 if bad; elsewhere -100;
- CHECK_i observes rock i: correct with probability (1 + 2^(-d / 20)) / 2 where d is the
  Euclidean distance to the rock; observation keys BAD = 0, GOOD = 1, NONE = 2.

gamma = 0.95. Rock layouts of (7, 8) and (11, 11) are those of the standard instances (the
RockSample_7_8 / 11_11 pomdpx files, used by DESPOT); (15, 15) is drawn once from a fixed
seed (DESPOT draws it at random too, so its layout is not the C++ one).

State: int32[] packed as DESPOT does, `(y * n + x) << k | rock_bits` (bit i: rock i good).
Lower bound: DESPOT's default "EAST": 10 * gamma^(n - x - 1) (walk east and exit).
Upper bound: DESPOT's default "MDP": the exact value with the rocks known, computed here by
dynamic programming over (last sampled rock, remaining good rocks) since moves are
deterministic: go to good rocks in the best order, then exit east.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from cidjax.despot.base import Model, StepOutput, ignore_params
from cidjax.despot.belief import ParticleBelief
from cidjax.despot.problems.problem import Problem

NORTH, EAST, SOUTH, WEST, SAMPLE = 0, 1, 2, 3, 4
BAD, GOOD, NONE = 0, 1, 2
DISCOUNT = 0.95
HALF_EFFICIENCY_DISTANCE = 20.0
UB_TABLE_MAX = 1 << 20  # largest state count whose upper bounds are tabulated

LAYOUTS = {
    (7, 8): ((2, 0), (0, 1), (3, 1), (6, 3), (2, 4), (3, 4), (5, 5), (1, 6)),
    (11, 11): (
        (0, 3),
        (0, 7),
        (1, 8),
        (2, 4),
        (3, 3),
        (3, 8),
        (4, 3),
        (5, 8),
        (6, 1),
        (9, 3),
        (9, 9),
    ),
}


def rock_layout(n: int, k: int) -> np.ndarray:
    """int32[k, 2] rock (x, y) cells: the standard layout, or a fixed-seed random one."""
    if (n, k) in LAYOUTS:
        return np.asarray(LAYOUTS[(n, k)], np.int32)
    rng = np.random.default_rng(1000 * n + k)
    cells = rng.choice(n * n, size=k, replace=False)
    return np.stack([cells % n, cells // n], axis=1).astype(np.int32)


def mdp_table(n: int, rocks: np.ndarray, gamma: float) -> np.ndarray:
    """f64[k, 2^k]: value after sampling rock i with good-rock set S left (i not in S)."""
    k = len(rocks)
    dist = np.abs(rocks[:, None, :] - rocks[None, :, :]).sum(-1)  # [k, k]
    exit_value = 10.0 * gamma ** (n - 1 - rocks[:, 0])  # [k]
    table = np.zeros((k, 1 << k))
    table[:, 0] = exit_value
    bits = 1 << np.arange(k)
    for s in range(1, 1 << k):
        members = np.nonzero(s & bits)[0]
        rest = s & ~bits[members]  # [m]
        cont = gamma ** dist[:, members] * (10.0 + gamma * table[members, rest][None, :])
        table[:, s] = np.maximum(exit_value, cont.max(axis=1))
    return table


class _RockSample:
    """Holds the instance constants; methods are the model's pure functions."""

    def __init__(self, n: int, k: int):
        self.n, self.k = n, k
        self.rocks = rock_layout(n, k)
        grid = np.full(n * n, -1, np.int32)
        for i, (x, y) in enumerate(self.rocks):
            grid[y * n + x] = i
        self.grid = jnp.asarray(grid)
        self.rock_xy = jnp.asarray(self.rocks, jnp.float32)
        self.rock_xy_i = jnp.asarray(self.rocks, jnp.int32)
        self.table = jnp.asarray(mdp_table(n, self.rocks, DISCOUNT), jnp.float32)
        self.start = (0, n // 2)
        # gamma^d for integer d (a lookup is much cheaper than pow on the CPU).
        self.gpow = jnp.asarray(DISCOUNT ** np.arange(4 * n), jnp.float32)
        # The upper bound of every state (index = the packed state) when that table is
        # small: one lookup instead of k (XLA:CPU gathers dominate the bound's cost).
        self.step_words, self.step_floats = self._step_tables()
        self.ub_table = None
        if n * n << k <= UB_TABLE_MAX:
            states = jnp.arange(n * n << k, dtype=jnp.int32)
            self.ub_table = jax.jit(jax.vmap(self.upper_bound_direct))(states)

    def unpack(self, s):
        rocks = s & ((1 << self.k) - 1)
        pos = s >> self.k
        return pos % self.n, pos // self.n, rocks

    def pack(self, x, y, rocks):
        return ((y * self.n + x) << self.k) | rocks

    def checked_rock(self, action):
        """int32: the rock a check action reads (clipped to a valid index otherwise)."""
        return jnp.clip(action - SAMPLE - 1, 0, self.k - 1)

    def sensor_efficiency(self, x, y, action):
        """f32: P(the check `action` from cell (x, y) reads its rock right), 0.5 * (1 +
        2^(-d / 20)) with d the Euclidean distance (cells) to the rock."""
        ci = self.checked_rock(action)
        d = jnp.sqrt(
            (x.astype(jnp.float32) - self.rock_xy[ci, 0]) ** 2
            + (y.astype(jnp.float32) - self.rock_xy[ci, 1]) ** 2
        )
        return 0.5 * (1.0 + jnp.exp2(-d / HALF_EFFICIENCY_DISTANCE))

    def _step_tables(self):
        """Per (cell, action): next cell, checked / sampled rock, exit flag (packed int32)
        and the rock-independent reward and sensor efficiency (f32[2]), read from
        `step_direct` itself, so that `step` is an exact rewrite with two lookups."""
        n, k = self.n, self.k
        a_num = 5 + k
        cells = jnp.arange(n * n, dtype=jnp.int32)
        acts = jnp.arange(a_num, dtype=jnp.int32)

        def entry(cell, action):
            x, y = cell % n, cell // n
            out = self.step_direct(self.pack(x, y, jnp.int32(0)), action, jnp.zeros((1,)))
            rock = jnp.where(
                action == SAMPLE,
                self.grid[cell],
                jnp.where(action > SAMPLE, action - SAMPLE - 1, -1),
            )
            reward = jnp.where(action == SAMPLE, jnp.where(rock >= 0, 0.0, -100.0), out.reward)
            eff = self.sensor_efficiency(x, y, action)
            word = (out.state >> k) | ((rock + 1) << 8) | (out.terminal.astype(jnp.int32) << 13)
            return word, jnp.stack([reward, eff])

        words, floats = jax.jit(jax.vmap(jax.vmap(entry, (None, 0)), (0, None)))(cells, acts)
        return words.reshape(-1), floats.reshape(-1, 2)

    def step(self, s, action, random):
        """`step_direct` with table lookups (see `_step_tables`)."""
        k = self.k
        rocks = s & ((1 << k) - 1)
        i = (s >> k) * (5 + k) + action
        word = self.step_words[i]
        floats = self.step_floats[i]
        rock = ((word >> 8) & 31) - 1
        good = (rocks >> jnp.maximum(rock, 0)) & 1
        sample = (action == SAMPLE) & (rock >= 0)
        reward = floats[0] + jnp.where(sample, jnp.where(good == 1, 10.0, -10.0), 0.0)
        new_rocks = jnp.where(sample, rocks & ~(1 << jnp.maximum(rock, 0)), rocks)
        seen = jnp.where(random[0] < floats[1], good, 1 - good)
        obs = jnp.where(action > SAMPLE, seen, NONE).astype(jnp.int32)
        nxt = (((word & 255) << k) | new_rocks).astype(jnp.int32)
        terminal = ((word >> 13) & 1) == 1
        return StepOutput(nxt, reward.astype(jnp.float32), obs, terminal)

    def step_direct(self, s, action, random):
        """The definition (Smith and Simmons 2004), computed directly."""
        u = random[0]
        n = self.n
        x, y, rocks = self.unpack(s)
        dx = jnp.array([0, 1, 0, -1], jnp.int32)
        dy = jnp.array([1, 0, -1, 0], jnp.int32)
        move = action < SAMPLE
        am = jnp.clip(action, 0, 3)
        nx, ny = x + dx[am], y + dy[am]
        inside = (nx >= 0) & (nx < n) & (ny >= 0) & (ny < n)
        exit_east = move & (am == EAST) & (nx >= n)
        move_reward = jnp.where(inside, 0.0, jnp.where(exit_east, 10.0, -100.0))
        mx = jnp.where(move & inside, nx, x)
        my = jnp.where(move & inside, ny, y)
        rock_here = self.grid[y * n + x]
        sample = action == SAMPLE
        good_here = (rocks >> jnp.maximum(rock_here, 0)) & 1
        sample_reward = jnp.where(rock_here >= 0, jnp.where(good_here == 1, 10.0, -10.0), -100.0)
        sampled_rocks = jnp.where(
            sample & (rock_here >= 0), rocks & ~(1 << jnp.maximum(rock_here, 0)), rocks
        )
        check = action > SAMPLE
        ci = self.checked_rock(action)
        eff = self.sensor_efficiency(x, y, action)
        good = (rocks >> ci) & 1
        seen = jnp.where(u < eff, good, 1 - good)
        obs = jnp.where(check, seen, NONE).astype(jnp.int32)
        reward = jnp.where(move, move_reward, jnp.where(sample, sample_reward, 0.0))
        nxt = self.pack(mx, my, jnp.where(sample, sampled_rocks, rocks)).astype(jnp.int32)
        return StepOutput(nxt, reward.astype(jnp.float32), obs, exit_east)

    def obs_likelihood(self, s, action, obs):
        x, y, rocks = self.unpack(s)
        check = action > SAMPLE
        ci = self.checked_rock(action)
        eff = self.sensor_efficiency(x, y, action)
        good = (rocks >> ci) & 1
        p_check = jnp.where(obs == good, eff, jnp.where(obs == 1 - good, 1.0 - eff, 0.0))
        return jnp.where(check, p_check, (obs == NONE).astype(jnp.float32)).astype(jnp.float32)

    def lower_bound(self, s):
        x, _, _ = self.unpack(s)
        return 10.0 * self.gpow[self.n - 1 - x]

    def upper_bound(self, s):
        if self.ub_table is not None:
            return self.ub_table[s]
        return self.upper_bound_direct(s)

    def upper_bound_direct(self, s):
        """The exact MDP value of the state: exit east now, or the best next good rock."""
        x, y, rocks = self.unpack(s)
        exit_value = 10.0 * self.gpow[self.n - 1 - x]
        dist = jnp.abs(self.rock_xy_i[:, 0] - x) + jnp.abs(self.rock_xy_i[:, 1] - y)  # [k]
        ids = jnp.arange(self.k)
        good = ((rocks >> ids) & 1) == 1
        rest = rocks & ~(1 << ids)
        cont = self.gpow[dist] * (10.0 + DISCOUNT * self.table[ids, rest])
        best = jnp.max(jnp.where(good, cont, -jnp.inf))
        return jnp.maximum(exit_value, best).astype(jnp.float32)

    def default_policy(self, s, last_obs, key):
        del s, last_obs, key
        return jnp.int32(EAST)

    def initial_belief(self, true_state) -> ParticleBelief:
        del true_state
        x, y = self.start
        rocks = np.arange(1 << self.k, dtype=np.int64)
        states = ((y * self.n + x) << self.k) | rocks
        return ParticleBelief(
            states=jnp.asarray(states, jnp.int32),
            weights=jnp.full((1 << self.k,), 1.0 / (1 << self.k), jnp.float32),
        )

    def sample_state(self, key):
        x, y = self.start
        rocks = jax.random.randint(key, (), 0, 1 << self.k, dtype=jnp.int32)
        return self.pack(jnp.int32(x), jnp.int32(y), rocks).astype(jnp.int32)


@functools.lru_cache(maxsize=8)
def rocksample(n: int = 7, k: int = 8, max_steps: int = 90) -> Problem:
    """RockSample(n, k) as a benchmark problem (exact enumerated belief over 2^k rock sets)."""
    if n < 2 or n > 15 or k < 1 or k > 15:
        raise ValueError(f"rocksample: need 2 <= n <= 15 and 1 <= k <= 15, got n={n}, k={k}")
    rs = _RockSample(n, k)
    model = Model(
        num_actions=5 + k,
        discount=DISCOUNT,
        step=ignore_params(rs.step),
        upper_bound=ignore_params(rs.upper_bound),
        lower_bound=ignore_params(rs.lower_bound),
        default_policy=ignore_params(rs.default_policy),
        obs_likelihood=ignore_params(rs.obs_likelihood),
        num_random=1,
        name=f"rocksample-{n}-{k}",
    )
    return Problem(
        name=f"rocksample-{n}-{k}",
        model=model,
        initial_belief=rs.initial_belief,
        sample_state=rs.sample_state,
        max_steps=max_steps,
    )
