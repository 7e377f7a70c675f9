"""The model card describes the run it ships: its robot, tiles and resolution, not fixed text."""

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


def test_model_card_writes_the_runs_robot_and_tiles():
    overrides = {
        "terrain": {"tile": {"size_m": 12.0, "resolution_m": 0.05}},
        "simulate": {"sim": {"robot": ROBOT}},
    }
    cfg = yaml.safe_dump(to_dict(pipeline_config("tiny", overrides)), sort_keys=False)
    card = model_card(_report(), cfg)
    assert "Robot: rover_x (1.1 x 0.8 x 0.5 m long x wide x high, 60 kg" in card
    assert "Procedural tiles (12 m x 12 m, 0.05 m cells)" in card
    assert "elevation maps at 0.05 m" in card
    assert "- One robot (rover_x)." in card
    assert "Resolution fixed at 0.05 m" in card
    assert "Hunter" not in card and "21 m" not in card and "0.04" not in card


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
    assert "at the same samples 12.0%" in text_old  # checkpoints fitted before the split rate
    assert "12.0% (the lower of 20.0% at the same samples and 12.0% over the split)" in text_new
    assert "larger of" not in text_new  # fitted before the balanced b: the safety b alone
    both = new | {"value": 2.1, "safety_value": 1.3, "balanced_value": 2.1}
    both |= {"balanced_accuracy_before": 0.84, "balanced_accuracy_after": 0.86}
    text_both = "\n".join(calibration_lines(temperature, both))
    assert "b = 2.10" in text_both and "the larger of the safety b 1.30" in text_both
    assert "balanced b 2.10 (the best balanced accuracy there: 84.0% -> 86.0%)." in text_both
    noted = "\n".join(calibration_lines(temperature, both | {"note": "refitted in May"}))
    assert "84.0% -> 86.0%) (refitted in May)." in noted
