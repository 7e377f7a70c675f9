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
