"""Travel simulation in MuJoCo (docs/design.md §5): the MuJoCo scene, placement, rollout protocol,
batch runners (one shard, local processes, Ray) and probe terrains for physics checks.

MuJoCo is imported only inside this package, so the rest of mtrmap works without it.
"""
