# beta-AgentFormer at AgentFormer's nuScenes size (model section = predictor.model.agentformer.PAPER);
# the paper trains 30 epochs, lambda = 16.
preset: paper
model:
  arch: beta_agentformer
  d_model: 256
  n_heads: 8
  d_ff: 512
  n_layers: 2
  dropout: 0.1
  nz: 2
  prior: learned
  use_map: true
  map_patch: 64
  map_dim: 32
  map_dropout: 0.3
  frame: scene
  residual: previous
train:
  epochs: 30
  batch_size: 8
  lr: 1.0e-4
  lr_step: 10
  lr_gamma: 0.5
  sample_k: 5
  kl_min_clip: 2.0
pref:
  weight: 16.0
  use_rate: 1.0
  eta: 10.0
  z_range: [0.05, 0.95]
  dims:
    - {dim: 0, metric: average_velocity}
data:
  map_patch: 64
  map_extent: 40.0
  use_map: true
