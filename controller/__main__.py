"""``python -m controller``: see :mod:`controller.cli`."""

from controller.cli import main

raise SystemExit(main())
