"""``python -m hil``: see :mod:`hil.cli`."""

from hil.cli import main

raise SystemExit(main())
