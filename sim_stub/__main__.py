"""``python -m sim_stub``: see :mod:`sim_stub.cli`."""

from sim_stub.cli import main

raise SystemExit(main())
