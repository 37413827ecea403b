"""Controllers: the human controller, RES-CLF, the ID-CLF-QP variants, swing and PD laws."""
