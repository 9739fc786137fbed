# pref-2d.yaml with each preference pair differing on its own semantic dim only (pair_rest: shared;
# the paper draws the other dims of the two samples independently): the lateral pair is then not
# confounded by the velocity latent (nuScenes lateral VR 2.63 % -> 1.04 %, README, lateral knob).
pref:
  pair_rest: shared
  dims:
    - {dim: 0, metric: average_velocity}
    - {dim: 1, metric: lateral_displacement}
