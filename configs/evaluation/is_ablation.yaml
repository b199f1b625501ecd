# The importance-sampling ablation (`cidjax sweep`): CID with and without importance
# sampling (cid-despot: the same search, every scenario weighted 1/K) over the number of
# scenarios K, with one trial per decision so that rare critical events are rarely
# sampled without IS. The paper's claim is that IS matters for rare critical events; at
# K = 100 and 4 trials both gave the same 100 adversarial episodes (docs/evaluation.md).
#   cidjax sweep configs/evaluation/is_ablation.yaml --out results/sweep-is
suite: adversarial
planners: [cid, cid-despot]
episodes: 40
seed: 0
batch_size: 4
chunk_steps: 40
out: results/sweep-is
gifs: false
batch_mode: map
planner_overrides:
  cid: {num_trials: 1}
  cid-despot: {num_trials: 1}
grid:
  num_scenarios: [4, 8, 16, 32]
