# The MLP reference CVAE (per-agent MLP, no map, no interaction, Beta latent).
preset: mlp
model:
  arch: mlp_cvae
  nz: 2
  hidden: 128
  depth: 2
train:
  epochs: 4
  batch_size: 32
  lr: 3.0e-3
  lr_step: 2
  lr_gamma: 0.5
  sample_k: 5
  kl_min_clip: 2.0
pref:
  weight: 16.0
  use_rate: 0.25
  eta: 10.0
  z_range: [0.05, 0.95]
  dims:
    - {dim: 0, metric: average_velocity}
data:
  use_map: false
