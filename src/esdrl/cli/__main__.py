"""``python -m esdrl.cli``: the ``esdrl`` command."""

from esdrl.cli.app import main

raise SystemExit(main())
