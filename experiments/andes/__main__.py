"""``python -m experiments.andes``: see :mod:`experiments.andes.cli`."""

from experiments.andes.cli import main

raise SystemExit(main())
