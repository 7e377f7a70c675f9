"""Scoring and fitting on held-out data: the geometric baseline fitted on the training split
(:mod:`.baseline`), test and sensor-map evaluation (:mod:`.evaluate`, :mod:`.sensor_eval`),
the calibration fitted on validation maps (:mod:`.calibrate`), speed (:mod:`.bench`) and the
run report (:mod:`.report`). Above the stages it scores (models, train, mapping), below the
workflows that call it."""
