"""Backups and regularisation: DESPOT's Backup (bounds from a node up to the root) and
ExploitBlockers (pruning with lambda > 0)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from cidjax.despot.base import SearchParams
from cidjax.despot.lockstep import any_search
from cidjax.despot.tree import Tree


def backup(tree: Tree, node: jax.Array, active: jax.Array) -> Tree:
    """DESPOT's Backup from `node` to the root (no-op when not `active`).

    Per level: Update(VNode) (bounds from the action nodes; lower only rises, upper only
    falls), then Update(QNode) of the parent action node through its running sums. The loop
    up the path reads the tree and carries only scalars and a record of the updates (so
    that under `vmap` it never selects over whole tree arrays); one scatter per array
    writes the record afterwards.
    """
    levels = tree.max_levels
    a_num = tree.num_actions
    big = tree.capacity  # out-of-range index: the write is dropped

    def cond(c):
        return c[0]

    def body(c):
        go, i, v, child_a, cl, cu, ct, rec = c
        exp = tree.expanded[v]
        default = tree.default_value[v]
        hit = jnp.arange(a_num) == child_a
        row_l = jnp.where(hit, cl, tree.q_lower[v])
        row_u = jnp.where(hit, cu, tree.q_upper[v])
        row_t = jnp.where(hit, ct, tree.q_util[v])
        old_l, old_u, old_t = tree.lower[v], tree.upper[v], tree.util_upper[v]
        new_l = jnp.where(exp, jnp.maximum(old_l, jnp.maximum(default, jnp.max(row_l))), old_l)
        new_u = jnp.where(exp, jnp.minimum(old_u, jnp.maximum(default, jnp.max(row_u))), old_u)
        new_t = jnp.where(exp, jnp.minimum(old_t, jnp.max(row_t)), old_t)
        p = tree.parent[v]
        has_parent = p >= 0
        pi = jnp.maximum(p, 0)
        a = jnp.maximum(tree.action[v], 0)
        sl = tree.q_sum_lower[pi, a] + (new_l - old_l)
        su = tree.q_sum_upper[pi, a] + (new_u - old_u)
        st = tree.q_sum_util[pi, a] + (new_t - old_t)
        ql = jnp.maximum(tree.q_lower[pi, a], sl)
        qu = jnp.minimum(tree.q_upper[pi, a], su)
        qt = jnp.minimum(tree.q_util[pi, a], st)
        vals = jnp.stack([new_l, new_u, new_t, sl, su, st, ql, qu, qt])
        rec = (
            rec[0].at[i].set(v),
            rec[1].at[i].set(jnp.where(has_parent, pi, big)),
            rec[2].at[i].set(a),
            rec[3].at[i].set(vals),
        )
        return has_parent, i + 1, pi, a, ql, qu, qt, rec

    rec = (
        jnp.full((levels,), big, jnp.int32),
        jnp.full((levels,), big, jnp.int32),
        jnp.zeros((levels,), jnp.int32),
        jnp.zeros((levels, 9), jnp.float32),
    )
    inf = jnp.float32(jnp.inf)
    init = (active, jnp.int32(0), node.astype(jnp.int32), jnp.int32(-1), -inf, inf, inf, rec)
    v, p, a, x = jax.lax.while_loop(cond, body, init)[-1]
    return tree.replace(
        lower=tree.lower.at[v].set(x[:, 0], mode="drop"),
        upper=tree.upper.at[v].set(x[:, 1], mode="drop"),
        util_upper=tree.util_upper.at[v].set(x[:, 2], mode="drop"),
        q_sum_lower=tree.q_sum_lower.at[p, a].set(x[:, 3], mode="drop"),
        q_sum_upper=tree.q_sum_upper.at[p, a].set(x[:, 4], mode="drop"),
        q_sum_util=tree.q_sum_util.at[p, a].set(x[:, 5], mode="drop"),
        q_lower=tree.q_lower.at[p, a].set(x[:, 6], mode="drop"),
        q_upper=tree.q_upper.at[p, a].set(x[:, 7], mode="drop"),
        q_util=tree.q_util.at[p, a].set(x[:, 8], mode="drop"),
    )


def _recompute_qsum(tree: Tree, p: jax.Array, a: jax.Array, lam: float, active) -> Tree:
    """Exact `reward + sum of children` of action node (p, a), after siblings changed
    (no-op unless `active`)."""
    ids = jnp.arange(tree.capacity)
    start = tree.child_start[p, a]
    mask = (ids >= start) & (ids < start + tree.child_count[p, a])
    r = tree.q_reward[p, a]
    sl = r + jnp.sum(jnp.where(mask, tree.lower, 0.0))
    su = r + jnp.sum(jnp.where(mask, tree.upper, 0.0))
    st = r + lam + jnp.sum(jnp.where(mask, tree.util_upper, 0.0))
    put = lambda arr, v: arr.at[p, a].set(jnp.where(active, v, arr[p, a]))  # noqa: E731
    return tree.replace(
        q_sum_lower=put(tree.q_sum_lower, sl),
        q_sum_upper=put(tree.q_sum_upper, su),
        q_sum_util=put(tree.q_sum_util, st),
        q_lower=put(tree.q_lower, jnp.maximum(tree.q_lower[p, a], sl)),
        q_upper=put(tree.q_upper, jnp.minimum(tree.q_upper[p, a], su)),
        q_util=put(tree.q_util, jnp.minimum(tree.q_util[p, a], st)),
    )


def _find_blocker(tree: Tree, node: jax.Array, lam: float) -> jax.Array:
    """DESPOT's FindBlocker: first ancestor b (from node up) with util(b) - count*lam <= default."""

    def cond(c):
        cur, count, found = c
        return (cur >= 0) & (found < 0)

    def body(c):
        cur, count, found = c
        blocked = tree.util_upper[cur] - count * lam <= tree.default_value[cur]
        found = jnp.where(blocked, cur, found)
        nxt = tree.parent[cur]
        return jnp.where(blocked, cur, nxt), count + 1, found

    _, _, found = jax.lax.while_loop(cond, body, (node, jnp.float32(1.0), jnp.int32(-1)))
    return found


def exploit_blockers(
    params: SearchParams, tree: Tree, node: jax.Array, lam: float, active: jax.Array
) -> Tree:
    """DESPOT's ExploitBlockers (regularisation with lambda > 0): prune dominated subtrees.

    No-op unless `active`; in a lockstep batch the loop runs while any search climbs.
    """

    def cond(c):
        _, cur, go = c
        return any_search(params, go)

    def body(c):
        tree, cur, go = c
        blocker = _find_blocker(tree, cur, lam)
        found = (blocker >= 0) & go
        is_root = tree.parent[cur] < 0
        own = is_root | (blocker == cur)
        ids = jnp.arange(tree.capacity)
        p = jnp.maximum(tree.parent[cur], 0)
        a = jnp.maximum(tree.action[cur], 0)
        start = tree.child_start[p, a]
        siblings = (ids >= start) & (ids < start + tree.child_count[p, a])
        target = jnp.where(own, ids == cur, siblings) & found
        dv = tree.default_value
        tree = tree.replace(
            lower=jnp.where(target, dv, tree.lower),
            upper=jnp.where(target, dv, tree.upper),
            util_upper=jnp.where(target, dv, tree.util_upper),
        )
        recompute = found & ~is_root
        tree = jax.lax.cond(
            any_search(params, recompute),
            lambda t: _recompute_qsum(t, p, a, lam, recompute),
            lambda t: t,
            tree,
        )
        tree = backup(tree, cur, found)
        up = tree.parent[cur]  # DESPOT: cur = cur->parent()->parent(), one belief level up
        return tree, jnp.maximum(up, 0), found & (up >= 0)

    tree, _, _ = jax.lax.while_loop(cond, body, (tree, node, active))
    return tree
