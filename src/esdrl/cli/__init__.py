"""The ``esdrl`` command line (``esdrl = "esdrl.cli:main"``; ``python -m esdrl.cli``).

    app       the parser, :func:`main`, and the train, eval, rollout, scenarios, ladder and
              migrate commands
    recipes   the reproduce, sweep and atlas commands
    checks    every option's check, once, at the boundary
    migrate   ``esdrl migrate DIR``: give a folder an older esdrl wrote what this one requires
"""

from esdrl.cli.app import build_parser, main

__all__ = ["build_parser", "main"]
