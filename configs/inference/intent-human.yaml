# Intent LSTM trained on the human-like world (configs/world/human.yaml, issue 23): the
# shipped intent.yaml's model, features and optimiser; normal drivers with in-lane offset
# and wander, 3-6 s lane changes with hesitation, and a wider desired-speed range (3-20
# m/s instead of 4-14); 2 s windows (8 steps, the paper's are 1 s), 6400 episodes (twice
# style-human.yaml's 3200, which reach style's in-world targets; intent needed the data)
# and the in-model window deltas. Weights: cidjax/inference/weights/human/intent.npz; figures in
# docs/inference.md. `world` is taken from the current folder: run from the repository root.
task: intent
seed: 0
epochs: 25
batch_size: 256
model:
  hidden: 64
  num_layers: 1
  head: 64
  deltas: true
optimizer:
  name: adam
  learning_rate: 0.003
  schedule: cosine
  grad_clip: 1.0
dataset:
  generator: world
  world: configs/world/human.yaml
  desired_speed: [3.0, 20.0]
  intensity: [0.8, 1.2]
  row_spacing: 35.0
  num_episodes: 6400
  episode_steps: 80
  num_vehicles: 8
  style_balance: [0.25, 0.25, 0.25, 0.25]
  intent_balance: [0.34, 0.33, 0.33]
  split: [0.8, 0.1, 0.1]
  noise_std: [0.0, 0.0]
  window_stride: 1
  window_steps: 8
  seed: 0
filter_forgetting: 0.8
