"""The one palette (esdrl.experiments.palette): a controller's label and colour."""

from __future__ import annotations


def test_an_unknown_controller_gets_a_label_and_its_own_colour() -> None:
    from esdrl.experiments.palette import COLORS, color, label

    assert label("es-new") == "es-new" and label("rl") == "RL-only"
    assert color("es-new") not in COLORS.values()
