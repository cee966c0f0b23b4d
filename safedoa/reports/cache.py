"""Where computed results are kept: a folder, set once, that the book's chapters (and a
reader's rerun, nbval, a sweep's run) compute through.

Every result is keyed by what it was made from and by the library's code
(`fileio.code_version`), and read back instead of computed again while they are the same:

- `model`: the network trained for (system, settings, seed) (`learner.cached_model`);
- `doa`: the true safe DOA on a grid (`values.cached_safe_doa`);
- `certificate`: a certificate of a system's network, made by `pipeline.certify` with
  given options, under SYSTEM-PROFILE[-LABEL].json, or beside it, under a name with the
  options' hash, where that file holds another certificate (`pipeline.certified`);
- `check`: `safedoa check`'s answer on a certificate (`check.kept_check`);
- `json`: any JSON-ready result by a name and its key (`fileio.cached_json`).
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class Cache:
    """Results of the `profile` (quick or paper) kept under `folder`."""

    folder: Path
    profile: str = "quick"

    def __post_init__(self):
        object.__setattr__(self, "folder", Path(self.folder))

    def path(self, system: str, label: str = "", suffix: str = ".json") -> Path:
        """SYSTEM-PROFILE[-LABEL]SUFFIX under the folder: where a chapter's result for a system
        is kept, so that another chapter finds it by the same name."""
        return self.folder / f"{system}-{self.profile}{'-' + label if label else ''}{suffix}"

    def model(self, system, settings=None, seed: int = 0, progress: bool = False):
        """(network, its file) for the system, `settings` (default: the profile's), seed."""
        from ..learning.learner import cached_model, settings_for

        return cached_model(system, settings or settings_for(system, self.profile), seed, self.folder, progress)

    def doa(self, system, grid: int, progress: bool = False):
        from ..truth.values import cached_safe_doa

        return cached_safe_doa(system, grid, self.folder, progress)

    def certificate(self, system, mlp, model_file, label: str = "", **options) -> tuple[dict, Path]:
        """(certificate, its file): `pipeline.certify(system, mlp, model_file, **options)`,
        kept as `path(system.name, label)`; where that file holds a certificate made
        otherwise by this code (another chapter's, say), this one is kept beside it, under a
        name with a hash of the options. A file made by another version of the code is stale
        and is replaced."""
        from ..base.fileio import code_version
        from ..certificates.pipeline import certified, reusable
        from ..check.reader import read_json

        out = self.path(system.name, label)
        if out.is_file():
            cert = reusable(out, system, model_file, **options)  # read once: certified would read it again
            if cert is not None:
                return cert, out
            try:
                stale = read_json(out).get("request", {}).get("code") != code_version()
            except (OSError, ValueError, AttributeError):
                stale = True  # unreadable: nothing to keep
            if stale:
                return certified(out, system, mlp, model_file, **options)
            key = json.dumps({k: v for k, v in options.items() if k not in ("progress", "doa")}, sort_keys=True,
                             default=repr)
            out = self.path(system.name, "-".join(filter(None, [label, hashlib.sha256(key.encode()).hexdigest()[:8]])))
        return certified(out, system, mlp, model_file, **options)

    def check(self, cert_path) -> dict:
        from ..check import kept_check

        return kept_check(cert_path)

    def json(self, name: str, key: dict, compute) -> dict:
        """`compute()`, kept as NAME.json under the folder with `key` and the code version."""
        from ..base.fileio import cached_json, code_version

        return cached_json(self.folder / f"{name}.json", {**key, "code": code_version()}, compute)
