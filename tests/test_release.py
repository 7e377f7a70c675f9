"""The model card describes the run it ships: its robot, tiles and resolution, not fixed text."""

import re

import yaml

from mtrmap.config import to_dict
from mtrmap.workflows.pipeline import pipeline_config
from mtrmap.workflows.release import model_card

ROBOT = {"name": "rover_x", "length_m": 1.1, "width_m": 0.8, "height_m": 0.5, "mass_kg": 60.0}
ROBOT["wheelbase_m"], ROBOT["chassis_width_m"] = 0.8, 0.7  # keeps the spec consistent


def _report() -> dict:
    scores = {"accuracy": 0.9, "balanced_accuracy": 0.88, "traversable_fraction": 0.6}
    return {
        "test": {name: scores for name in ("teacher", "student", "geometric")},
        "counts": {"train": {"samples": 10}},
        "bench": {
            "machine_line": "test CPU",
            "threads": 2,
            "backend": "torch",
            "student_fps": {"10": 9.0, "15": 5.0, "20": 3.0},
        },
    }


def numbers(text: str) -> set[float]:
    """Every number written in ``text``."""
    return {float(n) for n in re.findall(r"\d+(?:\.\d+)?", text)}


def section(card: str, heading: str) -> str:
    """The text under ``## heading`` up to the next heading."""
    return card.split(f"## {heading}\n", 1)[1].split("\n## ", 1)[0]


def test_model_card_writes_the_runs_robot_and_tiles():
    """The robot's name and size, the tiles' size and cell, from the run, not fixed text."""
    overrides = {
        "terrain": {"tile": {"size_m": 12.0, "resolution_m": 0.05}},
        "simulate": {"sim": {"robot": ROBOT}},
    }
    cfg = yaml.safe_dump(to_dict(pipeline_config("tiny", overrides)), sort_keys=False)
    card = model_card(_report(), cfg)
    robot_line = next(line for line in card.splitlines() if line.startswith("Robot:"))
    assert "rover_x" in robot_line and {1.1, 0.8, 0.5, 60.0} <= numbers(robot_line)
    assert {12.0, 0.05} <= numbers(section(card, "Data"))
    assert "rover_x" in section(card, "Known limits")
    assert 0.05 in numbers(section(card, "Known limits"))
    assert "Hunter" not in card and 21.0 not in numbers(card) and 0.04 not in numbers(card)
    assert "rear-braked" in section(card, "Known limits")  # an Ackermann robot brakes its rear


def test_model_card_states_the_downhill_rule_of_a_skid_robot():
    """A skid robot brakes every wheel; the card must not call it rear-braked."""
    skid = {**ROBOT, "drive": "skid"}
    cfg = pipeline_config("tiny", {"simulate": {"sim": {"robot": skid}}})
    card = model_card(_report(), yaml.safe_dump(to_dict(cfg), sort_keys=False))
    limits = section(card, "Known limits")
    assert "every wheel braked" in limits and "rear-braked" not in limits


def test_the_cards_simulate_commands_regenerate_the_runs_simulation_config():
    """The card's commands carry the whole simulation config (the release preset's 4 ms step
    and its 2 ms refinement are not `mtrmap simulate`'s defaults)."""
    from mtrmap.config import from_dict
    from mtrmap.sim.batch import SimulateConfig
    from mtrmap.workflows.release import dataset_commands

    cfg = pipeline_config("release")
    lines = dataset_commands(to_dict(cfg))
    start, end = lines.index("cat > simulate.yaml <<'EOF'"), lines.index("EOF")
    written = from_dict(SimulateConfig, yaml.safe_load("\n".join(lines[start + 1 : end])))
    assert written == cfg.simulate
    assert written.sim.physics.timestep_s == 0.004 and written.refine.kinds
    assert lines[-1].startswith("mtrmap simulate --terrains tiles --out data --config simulate")
    assert lines[-1].endswith("--only-splits test")  # the test figures need no training split


def test_the_card_names_the_clean_rates_the_unseen_penalty_was_fitted_to():
    from mtrmap.workflows.release import calibration_lines

    temperature = {"value": 0.9, "fitted_on": "val", "samples": 5, "ece_before": 0.02}
    temperature["ece_after"] = 0.01
    old = {"value": 1.15, "fitted_on": "val", "samples": 9, "false_traversable_rate_before": 0.2}
    old |= {"false_traversable_rate_after": 0.12, "clean_false_traversable_rate": 0.12}
    new = old | {"clean_false_traversable_rate_same_samples": 0.2}
    new |= {"clean_false_traversable_rate_split": 0.12}
    text_old = "\n".join(calibration_lines(temperature, old))
    text_new = "\n".join(calibration_lines(temperature, new))
    # checkpoints fitted before the split rate name the one rate they had
    assert {1.15, 20.0, 12.0} <= numbers(text_old) and "larger of" not in text_old
    # then both rates, and the lower one is the target; the safety b alone
    assert {20.0, 12.0} <= numbers(text_new) and "larger of" not in text_new
    both = new | {"value": 2.1, "safety_value": 1.3, "balanced_value": 2.1}
    both |= {"balanced_accuracy_before": 0.84, "balanced_accuracy_after": 0.86}
    text_both = "\n".join(calibration_lines(temperature, both))
    assert {2.1, 1.3, 84.0, 86.0} <= numbers(text_both) and "larger of" in text_both
    noted = "\n".join(calibration_lines(temperature, both | {"note": "refitted in May"}))
    assert "refitted in May" in noted and numbers(noted) == numbers(text_both)
