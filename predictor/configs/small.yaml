# beta-AgentFormer sized for this CPU (model section = predictor.model.agentformer.SMALL).
preset: small
model:
  arch: beta_agentformer
  d_model: 64
  n_heads: 2  # dh = 32; 4 heads of 16 cost ~1.5 ms more per prediction (8 agents, K = 9) at the same size
  d_ff: 128
  n_layers: 1
  dropout: 0.0  # short CPU trainings: dropout costs ~40 % of a step and does not pay off
  nz: 2
  prior: learned
  use_map: true
  map_patch: 32
  map_dim: 32
  map_dropout: 0.3
  frame: agent  # x along each agent's heading: val minADE_5 2.88 m after one epoch (scene frame: 4.50)
  residual: constant_velocity
train:
  epochs: 12  # the shipped checkpoints: ~55 min on one thread
  batch_size: 16  # windows per step, batched by similar agent counts (BucketBatchSampler)
  lr: 1.0e-3
  lr_step: 4
  lr_gamma: 0.5
  sample_k: 5
  kl_min_clip: 2.0
pref:
  # lambda: the summed-squares reconstruction gradient is ~250x the preference gradient at the
  # paper's 16, which never aligned the latent of the first (scene-frame) small model in 10 CPU
  # epochs; 1024 with the agent frame reaches an agent-wise VR of ~0.1-0.5 % within a few epochs
  # at no cost in accuracy (README, "Shipped checkpoints")
  weight: 1024.0
  use_rate: 0.25
  eta: 10.0
  z_range: [0.05, 0.95]
  dims:
    - {dim: 0, metric: average_velocity}
data:
  map_patch: 32
  map_extent: 40.0
  use_map: true
