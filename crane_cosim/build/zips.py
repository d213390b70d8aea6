"""Rewriting members of an FMU (a zip) in place, atomically (temporary file, rename)."""

from __future__ import annotations

import time
import zipfile
from pathlib import Path

__all__ = ["rewrite_zip"]


def rewrite_zip(zip_path: Path, replace: dict[str, bytes], add: dict[str, bytes] | None = None
                 ) -> None:
    """Rewrite ``zip_path`` with the members in ``replace`` changed and those in ``add``
    appended (shared libraries and the worker program get mode 755)."""
    tmp = zip_path.with_suffix(".tmp")
    missing = set(replace)
    with zipfile.ZipFile(zip_path) as zin, \
            zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            if item.filename in replace:
                missing.discard(item.filename)
                zout.writestr(item, replace[item.filename], zipfile.ZIP_DEFLATED)
            elif item.filename not in (add or {}):
                zout.writestr(item, zin.read(item.filename), zipfile.ZIP_DEFLATED)
        for name, data in (add or {}).items():
            info = zipfile.ZipInfo(name, date_time=time.localtime()[:6])
            executable = name.endswith((".so", "-worker")) or ".so." in name
            info.external_attr = (0o755 if executable else 0o644) << 16
            zout.writestr(info, data, zipfile.ZIP_DEFLATED)
    if missing:
        tmp.unlink()
        raise RuntimeError(f"{zip_path.name} has no member(s) {sorted(missing)}")
    tmp.replace(zip_path)


