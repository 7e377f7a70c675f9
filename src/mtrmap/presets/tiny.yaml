# The whole pipeline in a few minutes on 2 cores (end-to-end tests, CI).
terrain: {count: 4, tile: {size_m: 6.0}}
simulate: {plan: {samples: 800, shard_size: 100}}
teacher:
  model: {token_patch: 5, embed_dim: 64, mlp_dim: 128, depth: 2}
  train: {epochs: 3, batch_size: 64, lr: 1.0e-3, lr_min: 1.0e-5}
student:
  model: {width: 16}
  train: {epochs: 3, batch_size: 64, lr: 1.0e-3, lr_min: 1.0e-5}
  crops_per_tile: 40
bench_repeats: 1
