"""The one palette (esdrl.experiments.palette): a controller's label and colour."""

from __future__ import annotations


def test_an_unknown_controller_gets_a_label_and_its_own_colour() -> None:
    from esdrl.control import REGISTRY
    from esdrl.experiments.palette import color, label

    assert label("es-new") == "es-new" and label("rl") == "RL-only"
    assert color("es-new") not in {s.color for s in REGISTRY.values()}
