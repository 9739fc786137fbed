# Two semantic knobs (apply on top of a preset with --config): latent dim 0 orders the
# average velocity, dim 1 the lateral displacement of the final position (m, left positive).
# Each dim gets its own preference pair per agent (predictor.prefcvae.sample_pairs).
pref:
  dims:
    - {dim: 0, metric: average_velocity}
    - {dim: 1, metric: lateral_displacement}
