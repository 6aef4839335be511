"""``python -m plc_runtime`` = the ``softplc`` command."""

from plc_runtime.apps.cli import main

raise SystemExit(main())
