"""``python -m voxelize_cli``: the same command as ``voxelize``."""

from .cli import main

raise SystemExit(main())
