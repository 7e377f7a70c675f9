"""Travel simulation in MuJoCo (DESIGN §5): scene, placement, rollout protocol, batch runners.

MuJoCo is imported only inside this package, so the rest of mtrmap works without it.
"""
