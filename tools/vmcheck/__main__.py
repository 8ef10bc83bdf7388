"""``python -m tools.vmcheck``: the differential check's command line (see the package's docstring)."""

from .run import main

raise SystemExit(main())
