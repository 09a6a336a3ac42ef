"""``python -m pqlf``: the same as the ``pqlf`` console script."""

from pqlf.cli import main

raise SystemExit(main())
