"""The closed loop: the robot senses, fuses, maps, plans and drives on its own in the MuJoCo
simulation (``mtrmap navigate``, :mod:`.loop`), replanning with hysteresis
(:mod:`.replanner`). It sits above the stages it strings together (sim, sensing, mapping,
plan)."""
