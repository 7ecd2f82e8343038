"""The run store of the studies: each finished run kept on disk as it finishes and read back
instead of simulated again, so a stopped study started again runs only what is missing.

One folder, one run a key: ``<key>.json`` (the run's record: status, metrics, …, strict
JSON) and, for a run whose arrays are kept, ``<key>.npz``. Both are written atomically
(:func:`~drake_aic.runs.outputs.write_atomic`), the arrays first, so a record on disk always
has its arrays. A record that cannot be read back (truncated, edited by hand, another
program's file) or lacks its arrays is treated as missing: the run is simulated again and the
file replaced. The key is the caller's, usually :func:`~drake_aic.runs.sweep.run_id` (the
resolved scenario and the package version).

With ``code_stamp=True`` the folder also records a digest of the package's source
(``code.txt``); a folder written by other code is emptied, with a note on stderr, before
use, so no study mixes runs of two versions of the code. ``reproduce panda``,
``reproduce controllers`` and ``reproduce faults`` (through the ``store`` of
:func:`~drake_aic.runs.sweep.simulate_many`) stamp their stores; ``reproduce robots`` keys on
the run id only (its runs are long and its report is re-rendered after template changes).
"""

from __future__ import annotations

import hashlib
import json
import os
import pathlib
import shutil
import sys
import zipfile

import numpy as np

CODE_STAMP = "code.txt"


def code_digest() -> str:
    """16 hex digits of a SHA-256 over the package's ``*.py`` files (path and content)."""
    root = pathlib.Path(__file__).resolve().parents[1]
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        digest.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()[:16]


class RunStore:
    """Finished runs in ``folder``, by key (see the module's docstring).

    Args:
        folder: created if missing.
        code_stamp: empty a folder written by other code of the package before use.
        required: keys a record must have to count as whole (others are run again).
    """

    def __init__(self, folder: str, *, code_stamp: bool = False, required=("status",)):
        self.folder = folder
        self.required = frozenset(required)
        self.code = code_digest() if code_stamp else None
        if self.code is not None and os.path.isdir(folder):
            stamp = os.path.join(folder, CODE_STAMP)
            old = open(stamp).read().strip() if os.path.isfile(stamp) else None
            if old != self.code:
                print(f"note: {folder} holds runs of other code ({old}); they are deleted and run again", file=sys.stderr)
                shutil.rmtree(folder)
        os.makedirs(folder, exist_ok=True)
        if self.code is not None and not os.path.isfile(os.path.join(folder, CODE_STAMP)):
            with open(os.path.join(folder, CODE_STAMP), "w") as f:
                f.write(self.code + "\n")
        #: keys found in the folder when the store was opened (runs of an earlier start)
        self.earlier = frozenset(name[:-5] for name in os.listdir(folder) if name.endswith(".json"))

    def path(self, key: str, ext: str = ".json") -> str:
        return os.path.join(self.folder, key + ext)

    def get(self, key: str, arrays: bool = False) -> dict | None:
        """The record of ``key`` (non-finite strings made floats), or None if there is no whole
        record; with ``arrays``, also ``record["data"]``, the arrays (None if they must exist
        and do not: the run is then missing)."""
        from drake_aic.config import from_json_safe

        try:
            with open(self.path(key)) as f:
                record = from_json_safe(json.load(f))
        except (OSError, ValueError, UnicodeDecodeError):
            return None
        if not isinstance(record, dict) or not self.required <= set(record):
            return None
        if arrays:
            try:
                with np.load(self.path(key, ".npz")) as z:
                    record["data"] = {k: z[k] for k in z.files}
            except (OSError, ValueError, EOFError, zipfile.BadZipFile):
                return None
        return record

    def put(self, key: str, record: dict, data: dict | None = None) -> None:
        """Keeps ``record`` (and ``data``, its arrays) under ``key``: arrays first, then the
        record, each atomically."""
        from drake_aic.config import json_safe
        from drake_aic.runs.outputs import save_npz, write_json

        if data is not None:
            save_npz(self.path(key, ".npz"), data)
        write_json(self.path(key), json_safe(record))
