# A usable model for a new robot in one sitting on a 2-core CPU (issue 31): the release recipe
# (every terrain kind, 4 ms steps with 2 ms near sharp edges, the height-channel teacher, the
# masked student with lidar views) on about a third of its terrain and samples, and the student
# trained for as many epochs on fewer crops. Run it as
#   mtrmap pipeline --preset robot --robot robot.yaml --out runs/mine
# Its cost and accuracy against the release recipe, both on the Hunter SE, are on the "Your own
# robot" page of the guide. Data scaling (docs/experiments/data_scaling.md): a quarter of the
# release teacher's data at equal compute cost it 1.5 points of test accuracy.
terrain:
  count: 24
  tile:
    kinds: []
    kind_weights: {narrow_path: 2.0, beams: 1.5, planks: 1.5, steep_slope: 1.5}
simulate:
  plan: {samples: 100000}
  sim: {physics: {timestep_s: 0.004}}
  refine:
    kinds: [stepping_stones, rings, crossings, tilted_plates, rough_stairs]
    timestep_s: 0.002
teacher:
  model: {token_patch: 5, height_channel: true}
  train: {epochs: 8, batch_size: 256, lr: 1.0e-3, lr_min: 1.0e-5, beta1: 0.9}
student:
  model: {width: 16, residual_blocks: 1, hdc_dilations: [3, 5, 10], mask_input: true, grad_clip_m: 0.7}
  train: {epochs: 30, batch_size: 128, lr: 2.0e-3, lr_min: 1.0e-5, beta1: 0.9, precision: auto}
  crops_per_tile: 500
  crop_kind_weights: {narrow_path: 4.0}
  pattern_balance: 0.5
  sensor: {fraction: 0.6, views_per_tile: 4}
bench_repeats: 3
