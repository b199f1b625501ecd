# Driving-style LSTM (4 classes: normal, longitudinally, laterally, both erratic).
# Input: the paper's window [dx, dy, d_center] x 4 steps; `deltas` also feeds the LSTM
# the standardised step-to-step changes of that window (computed inside the model).
# Test accuracy 0.919 (without deltas, old schedule: 0.870); see docs/inference.md.
task: style
seed: 0
epochs: 40
batch_size: 1024
model:
  hidden: 64
  num_layers: 1
  head: 64
  deltas: true
optimizer:
  name: adam
  learning_rate: 0.01
  schedule: cosine
  grad_clip: 1.0
dataset:
  generator: world
  num_episodes: 800
  episode_steps: 80
  num_vehicles: 8
  style_balance: [0.25, 0.25, 0.25, 0.25]
  intent_balance: [0.34, 0.33, 0.33]
  split: [0.8, 0.1, 0.1]
  noise_std: [0.0, 0.0]
  window_stride: 1
  seed: 0
filter_forgetting: 0.8
