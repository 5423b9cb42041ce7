"""``python -m voxelize_cli``: the same command as ``voxelize``."""

from .entry import main

raise SystemExit(main())
