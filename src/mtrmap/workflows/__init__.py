"""Workflows: commands that string the stages together (pipeline, demo, bench, evaluate, report,
release). They sit above every stage; no stage imports them."""
