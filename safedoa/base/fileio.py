"""Files: atomic writes, and the code version that cached results are keyed by.

An atomic write goes to a temporary file in the same folder, then is renamed: an interrupted
or failed write leaves the previous file (if any) untouched and no partial file behind. The
new file gets the usual permissions (0666 minus the umask).
"""
from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path


def atomic_write(path, write) -> Path:
    """Call `write(binary file object)`, then move the result to `path`."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def code_version(notebooks: bool = False) -> str:
    """A hash of the library's source (and of the notebooks', with `notebooks`): what a
    cached model, certificate or sweep run was made by, so that a change to the code makes
    them again instead of reusing them. The CPU kernels the process is pinned to
    (`kernels.PINNED`, or "native") are hashed with it: a result computed on other kernels
    is computed again."""
    from . import kernels

    lib = Path(__file__).parents[1]  # the package safedoa, above this stage
    files = [*lib.rglob("*.py"), *((lib.parent / "notebooks").glob("*.md") if notebooks else ())]
    h = hashlib.sha256(json.dumps(kernels.PINNED if kernels.pinned() else "native", sort_keys=True).encode())
    for p in sorted(files):
        h.update(p.relative_to(lib.parent).as_posix().encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


def cached_json(path, key: dict, compute) -> dict:
    """`compute()` (a JSON-ready dict), stored at `path` beside `key` (what it was computed
    from, code version included); read back instead of computed again while `key` is the
    same. An unreadable or mismatched file is recomputed and replaced (atomically)."""
    path, key = Path(path), json.loads(json.dumps(key))
    try:
        stored = json.loads(path.read_text())
        if stored.get("key") == key:
            return stored["value"]
    except (OSError, ValueError, AttributeError, KeyError):
        pass
    value = compute()
    atomic_write(path, lambda fh: fh.write(json.dumps({"key": key, "value": value}, indent=1).encode()))
    return value


def cached_arrays(path: Path, keys: tuple, compute) -> dict:
    """The arrays `keys` saved at `path` (an .npz), or `compute()`'s (a dict of them), saved
    there atomically; a missing, unreadable or incomplete file is computed again."""
    import io
    import zipfile

    import numpy as np

    try:
        with np.load(path) as z:
            return {k: z[k] for k in keys}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):  # not there yet, or unreadable
        pass
    arrays = compute()
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    atomic_write(path, lambda fh: fh.write(buf.getvalue()))
    return arrays
