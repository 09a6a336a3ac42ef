"""``python -m hil.latency``: see :mod:`hil.latency.cli`."""

from hil.latency.cli import main

raise SystemExit(main())
