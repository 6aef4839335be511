"""``python -m plc_runtime`` = the ``softplc`` command."""

from plc_runtime.cli import main

raise SystemExit(main())
