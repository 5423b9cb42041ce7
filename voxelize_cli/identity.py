"""What an output records of how it was made, so that a later run can tell it is up to date: the options'
fingerprint (with the content of every file an option names), and the size and SHA-256 of the input and of
every companion file it read, and the companions it looked for in vain (`plan.up_to_date` reads them back).
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import fields as dataclass_fields
from pathlib import Path
from typing import TYPE_CHECKING

from . import __version__
from .errors import InputError
from .io import LoadedModel
from .io.companions import FileIdentity

if TYPE_CHECKING:
    from .api import ConvertOptions


#: The options that name a file. Each such file is an input of every conversion: fingerprinted by its content
#: (`options_fingerprint`), never replaced by an output, and shipped to a cluster's workers with the model.
FILE_OPTIONS = {"palette_file": "palette image"}


def option_files(options: ConvertOptions) -> dict[str, Path]:
    """The files that `options` name, by field (`FILE_OPTIONS` that are set)."""
    return {name: Path(getattr(options, name)) for name in FILE_OPTIONS if getattr(options, name) is not None}


def options_fingerprint(options: ConvertOptions) -> str:
    """A short hash of the options and the version: equal fingerprints make equal outputs from equal inputs.

    Only the options set away from their defaults count (with the version, which a change of a default comes
    with): an option added later leaves the fingerprints of outputs made without it as they were.

    A file that an option names counts by its size and SHA-256, not by its path: editing the file changes
    the fingerprint (the outputs made with it are rebuilt), and a copy of it elsewhere (a cluster worker's)
    gives the same one.

    Raises
    ------
    InputError
        When such a file cannot be read.
    """
    fields = {f.name: getattr(options, f.name) for f in dataclass_fields(options)
              if getattr(options, f.name) != f.default}
    for name, path in option_files(options).items():
        try:
            identity = FileIdentity.of_file(path)
        except OSError as err:
            raise InputError(f"cannot read the {FILE_OPTIONS[name]} ({err.strerror or err.__class__.__name__}); "
                             f"check the --{name.replace('_', '-')} path", path=str(path)) from None
        fields[name] = {"size": identity.size, "sha256": identity.sha256}
    text = json.dumps({"version": __version__, **fields}, sort_keys=True)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


def output_metadata(input_path: str | os.PathLike, model: LoadedModel, options: ConvertOptions) -> dict:
    """What the output records about how it was made (for incremental runs): the options' fingerprint,
    the input's size and SHA-256, the same for every companion file read, and the companion files
    looked for in vain (paths relative to the input's folder)."""
    base = os.path.dirname(os.path.abspath(input_path))

    def relative(path) -> str:
        return Path(os.path.relpath(os.path.abspath(path), base)).as_posix()

    companions = {relative(p): identity for p, identity in model.companions.items()}
    return {"generator": "voxelize", "options": options_fingerprint(options),
            "input": {"size": model.identity.size, "sha256": model.identity.sha256},
            "companions": [{"path": name, "size": companions[name].size, "sha256": companions[name].sha256}
                           for name in sorted(companions)],
            "missing": sorted({relative(p) for p in model.missing})}
