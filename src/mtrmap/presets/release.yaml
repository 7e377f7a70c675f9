# What trains the release model (v0.5, shipped) on one 2-core CPU machine (see README for costs).
# Terrain: every registered kind, the ten procedural ones of v0.1 and the structured ones of
# terrain/structures.py (rocks, block grids, stepping stones, beams, stairs, rings, ...), with
# the kinds whose cells are traversable at some headings only drawn more often (narrow paths,
# beams and planks over gaps, steep slopes).
# The student is the cheaper one of the cost frontier (README, "A student that fits plain
# CPUs"): stem, one residual block and a dilated head (3, 5, 10), with the unknown-mask input
# and privileged distillation on simulated lidar maps (README, "Maps as robots see them"), and
# one-cell jumps clipped at 0.7 m, above the robot's 0.68 m (README, "Clipping tall jumps").
# v0.3 (shipped before v0.5): 56 tiles, 160,000 samples at 8 ms, teacher 8 epochs, no clip.
terrain:
  count: 64
  tile:
    kinds: []
    kind_weights: {narrow_path: 2.0, beams: 1.5, planks: 1.5, steep_slope: 1.5}
# Simulation at 4 ms, and 2 ms within reach of the five kinds whose sharp edges need it, so that
# every kind's labels agree with a quarter of its step on >= 97 % of samples (README,
# Simulation; benchmarks/sim_fidelity.py --per-kind).
simulate:
  plan: {samples: 300000}
  sim: {physics: {timestep_s: 0.004}}
  refine:
    kinds: [stepping_stones, rings, crossings, tilted_plates, rough_stairs]
    timestep_s: 0.002
# The teacher reads each position's height above the patch mean beside the 8 differences
# (README, "Where v0.4 stands": +0.7 test accuracy, +0.5 balanced at the same cost).
teacher:
  model: {token_patch: 5, height_channel: true}
  train: {epochs: 6, batch_size: 256, lr: 1.0e-3, lr_min: 1.0e-5, beta1: 0.9}
student:
  model: {width: 16, residual_blocks: 1, hdc_dilations: [3, 5, 10], mask_input: true, grad_clip_m: 0.7}
  # auto: bf16 where the CPU computes it (AMX, AVX-512 BF16; v0.5 was trained so), fp32 on an
  # AVX2 CPU, where emulated bf16 makes a step 8.6x slower (benchmarks/student_train_speed.py)
  train: {epochs: 30, batch_size: 128, lr: 2.0e-3, lr_min: 1.0e-5, beta1: 0.9, precision: auto}
  crops_per_tile: 500
  crop_kind_weights: {narrow_path: 4.0}
  pattern_balance: 0.5
  # 60 % of the crops read a lidar view of their tile: 4 views per tile, each a random
  # trajectory of 6-16 poses with a VLP-16 or OS1-32 at a random mount height, noise, dropout
  # and drift (train/sensor_views.py for the ranges).
  sensor: {fraction: 0.6, views_per_tile: 4}
