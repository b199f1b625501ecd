"""The read-only tree walk of DESPOT's Trial loop: selection by the best upper bound and
the weighted excess uncertainty, until some work (an expansion, a backup, ExploitBlockers)
is due."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from cidjax.despot.base import SearchParams
from cidjax.despot.tree import Tree, excess_uncertainty, gap, weu

_ROOT = Tree.ROOT_INDEX


@struct.dataclass
class WalkState:
    """The small carry of the read-only tree walk (all scalars)."""

    cur: jax.Array
    in_trial: jax.Array
    pending: jax.Array  # cur is a leaf that needs an expansion
    ending: jax.Array  # the trial ended: back up from backup_at
    backup_at: jax.Array
    check: jax.Array  # lambda > 0: cur needs ExploitBlockers before its visit
    checked: jax.Array
    done: jax.Array
    num_trials: jax.Array
    max_depth: jax.Array


def walk(
    params: SearchParams, tree: Tree, w: WalkState, exhausted: jax.Array, trial_limit: jax.Array
) -> WalkState:
    """Walk the tree (read-only) until some work is due: an expansion, a backup at the end
    of a trial, ExploitBlockers (lambda > 0), or the end of the search.

    One iteration is one node visit of DESPOT's Trial loop: starting a trial at the root,
    the gap test, selection (best upper bound, then best WEU) and the loop condition
    (depth < D and WEU > 0). The loop carries only scalars, so that under `vmap` it does
    not select over the whole tree at every step.
    """
    xi = params.xi
    lam = params.pruning_constant
    d_max = params.max_depth
    width = min(params.num_scenarios, tree.capacity)

    def cond(c):
        return ~(c.done | c.pending | c.ending | c.check)

    def body(c):
        root_gap = gap(tree, _ROOT)
        can_start = (c.num_trials < trial_limit) & (root_gap > 1e-6) & ~exhausted
        start = ~c.in_trial
        cur = jnp.where(start, _ROOT, c.cur)
        in_trial = c.in_trial | (start & can_start)
        done = start & ~can_start
        num_trials = c.num_trials + (start & can_start).astype(jnp.int32)
        visiting = in_trial & ~done
        max_depth = jnp.where(visiting, jnp.maximum(c.max_depth, tree.depth[cur]), c.max_depth)
        checked = c.checked & ~start
        if lam > 0:
            check = visiting & ~checked
            visiting = visiting & ~check
        else:
            check = jnp.bool_(False)
        closed = gap(tree, cur) <= 0
        leaf = ~tree.expanded[cur]
        pending = visiting & ~closed & leaf
        selecting = visiting & ~closed & ~leaf
        # Best upper bound action (first maximum, as DESPOT's strict >).
        a_star = jnp.argmax(tree.q_upper[cur]).astype(jnp.int32)
        start_id = tree.child_start[cur, a_star]
        count = tree.child_count[cur, a_star]
        # The children are contiguous: read them with slices (cheaper than gathers). The
        # A*K slack slots past N keep the slice in range (dynamic_slice would clamp).
        lo = jnp.minimum(start_id, tree.capacity - width)
        sl = lambda x: jax.lax.dynamic_slice(x, (lo,), (width,))  # noqa: E731
        ids = lo + jnp.arange(width, dtype=jnp.int32)
        scores = excess_uncertainty(sl(tree.upper), sl(tree.lower), sl(tree.weight), root_gap, xi)
        in_range = (ids >= start_id) & (ids < start_id + count)
        scores = jnp.where(in_range, scores, -jnp.inf)
        # DESPOT keeps the last child with the maximal WEU (>=), children in obs order.
        child = ids[width - 1 - jnp.argmax(scores[::-1])]
        has_child = count > 0
        moved = selecting & has_child
        nxt = jnp.where(moved, child, cur)
        go_on = (tree.depth[nxt] < d_max) & (weu(tree, nxt, xi) > 0)
        ending = visiting & (closed | (selecting & ~has_child) | (moved & ~go_on))
        max_depth = jnp.where(moved, jnp.maximum(max_depth, tree.depth[nxt]), max_depth)
        return WalkState(
            cur=nxt,
            in_trial=in_trial,
            pending=pending,
            ending=ending,
            backup_at=jnp.where(moved, nxt, cur),
            check=check,
            checked=jnp.where(moved, False, checked),
            done=done,
            num_trials=num_trials,
            max_depth=max_depth,
        )

    return jax.lax.while_loop(cond, body, w)
