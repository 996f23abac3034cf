"""``python -m benchmarks.scaling``: see :mod:`benchmarks.scaling.cli`."""

from benchmarks.scaling.cli import main

raise SystemExit(main())
