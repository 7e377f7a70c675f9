"""Workflows: the commands that string the stages together (pipeline, demo, ship). They sit
above every stage and above :mod:`mtrmap.evaluation`; nothing imports them but the CLI."""
