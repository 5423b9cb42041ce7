"""A `dask worker --preload` for the tests: a worker that is given a model whose name has ``poison`` in it dies on the spot
(``os._exit``), as a worker killed by the kernel's OOM killer or a segfault would. Everything else converts
as on any worker."""

from __future__ import annotations

import os

from voxelize_cli import cluster

# A preload may run twice in one process (the nanny's and the worker's start-up): wrap the original once.
_convert_bundle = getattr(cluster, "_unpoisoned_convert_bundle", cluster.convert_bundle)
cluster._unpoisoned_convert_bundle = _convert_bundle


def _dies_on_poison(b):
    if "poison" in os.path.basename(b.model):
        os._exit(1)
    return _convert_bundle(b)


cluster.convert_bundle = _dies_on_poison
