"""Filling a disk, for the full-disk tests (the small_disk fixture of conftest.py mounts one)."""

from __future__ import annotations

import errno
from pathlib import Path


def fill(disk: Path) -> Path:
    """Write zeros into ``disk/filler`` until the filesystem is full; the filler's path (delete it to free the
    space)."""
    filler = disk / "filler"
    with open(filler, "wb", buffering=0) as f:  # unbuffered: nothing left to flush on close
        try:
            while True:
                f.write(b"\0" * 4096)
        except OSError as err:
            if err.errno != errno.ENOSPC:
                raise
    return filler
