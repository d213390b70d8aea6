"""Checkpoints of an :class:`~.execution.Execution`: its whole state in one file, with the
identities it must be resumed with.

The file is a zip archive (deflated), written atomically (a temporary file beside it,
flushed and fsynced, renamed over the old one, the folder fsynced), so it always holds
either the previous checkpoint or the new one, never a torn one:

* ``checkpoint.json`` -- the header: ``format`` (``"crane-cosim-checkpoint"``),
  ``version`` (1), ``time`` and ``step_count`` of the master, ``algorithm`` (its state: step
  count, input buffers, filtered outputs), ``manipulators`` (each one's JSON state, ``null``
  for those without state, e.g. time-function profiles), ``identity`` (below), ``extra``
  (what the application adds, e.g. the recorder's position), ``slaves``
  (``{name: {"member", "size", "sha256"}}``) and ``written`` (UTC, for people);
* ``slaves/<name>.bin`` -- each FMU's state as ``fmi2SerializeFMUstate`` gives it.

Integrity: every member has its zip CRC-32, every FMU state its SHA-256 in the header;
floats go through JSON as ``repr`` does, which round-trips every double exactly.

Identity (:func:`execution_identity`): the system's name and a SHA-256 of its
``SystemStructure.ssd``; per component the FMU's model name, GUID (a new one per build) and
the SHA-256 of the FMU file; the communication step and start time; the applied parameters
(``{component: {variable: value}}``, and their SHA-256 over canonical JSON) and the
manipulators' identities (``identity()`` if
they have one, else the class name). An application adds its options. :func:`check_identity`
names the first difference.
"""

from __future__ import annotations

import datetime
import hashlib
import json
import math
import zipfile
from dataclasses import dataclass
from pathlib import Path

from .files import atomic_write
from .manipulators import Identified

__all__ = ["CheckpointError", "Checkpoint", "execution_identity", "write_checkpoint",
           "read_checkpoint", "check_identity", "restore_checkpoint", "FORMAT", "VERSION",
           "file_sha256"]

FORMAT = "crane-cosim-checkpoint"
VERSION = 1
_HEADER = "checkpoint.json"


class CheckpointError(ValueError):
    """A checkpoint that cannot be used: damaged, of another format, system, build or
    options (one line)."""


def file_sha256(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _plain(v):
    """A parameter value as JSON keeps it (numpy scalars to Python)."""
    if hasattr(v, "item") and not isinstance(v, (str, bytes)):
        return v.item()
    return v


def _manipulator_identity(m) -> object:
    if isinstance(m, Identified):
        return m.identity()
    return type(m).__name__


def execution_identity(ex) -> dict:
    """What a checkpoint of ``ex`` must be resumed with (see the module docstring)."""
    system = ex.system
    comps = {}
    for name, slave in ex.slaves.items():
        md = getattr(slave, "md", None)
        ident = {"model": getattr(md, "modelName", type(slave).__name__),
                 "guid": getattr(md, "guid", None)}
        if system is not None and name in system.components:
            ident["fmu_sha256"] = file_sha256(system.components[name].fmu)
        comps[name] = ident
    params = {c: {k: _plain(v) for k, v in sorted(p.items())}
              for c, p in sorted(ex.parameters.items())}
    ident = {"components": comps, "step": ex.step_size, "start_time": ex.start_time,
             "parameters": params,
             "parameters_sha256": hashlib.sha256(_json(params).encode()).hexdigest(),
             "manipulators": [_manipulator_identity(m) for m in ex.manipulators]}
    if system is not None:
        ssd = Path(system.root) / "SystemStructure.ssd"
        ident["system"] = {"name": system.name,
                           "ssd_sha256": file_sha256(ssd) if ssd.exists() else None}
    return ident


def _json(obj) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"))


def _differs(saved, now, path: str) -> str | None:
    """The first place where two JSON-able values differ, as ``path: saved (now now)``."""
    if isinstance(saved, dict) and isinstance(now, dict):
        for k in sorted(set(saved) | set(now), key=str):
            if k not in now:
                return f"{path}{k}: in the checkpoint, not now"
            if k not in saved:
                return f"{path}{k}: not in the checkpoint"
            d = _differs(saved[k], now[k], f"{path}{k}.")
            if d:
                return d
        return None
    if isinstance(saved, list) and isinstance(now, list) and len(saved) == len(now):
        for i, (a, b) in enumerate(zip(saved, now)):
            d = _differs(a, b, f"{path}{i}.")
            if d:
                return d
        return None
    if _json(saved) != _json(now):
        s, n = _json(saved), _json(now)
        s, n = (x if len(x) <= 60 else x[:57] + "..." for x in (s, n))
        return f"{path.rstrip('.')}: {s} (now {n})"
    return None


def write_checkpoint(path: str | Path, ex, identity: dict, extra: dict | None = None) -> int:
    """Save ``ex``'s state now into ``path`` (atomically); returns the file's size in bytes.
    ``identity`` is :func:`execution_identity` plus the application's options (compute it
    once per run: it hashes the FMU files)."""
    state = ex.save_state()
    try:
        blobs = ex.serialize_state(state)
    finally:
        ex.free_state(state)
    for i, ms in enumerate(state.manipulators):
        try:
            json.dumps(ms, allow_nan=True)
        except (TypeError, ValueError):
            raise CheckpointError(f"manipulator {i} ({type(ex.manipulators[i]).__name__})"
                                  " has a state that is not JSON data") from None
    header = {"format": FORMAT, "version": VERSION, "time": state.time,
              "step_count": ex.step_count, "algorithm": state.algorithm,
              "manipulators": state.manipulators, "identity": identity,
              "extra": extra or {},
              "slaves": {n: {"member": f"slaves/{n}.bin", "size": len(b),
                             "sha256": hashlib.sha256(b).hexdigest()}
                         for n, b in blobs.items()},
              "written": datetime.datetime.now(datetime.timezone.utc).isoformat(
                  timespec="seconds")}
    text = json.dumps(header, indent=1, sort_keys=True).encode()

    def write(f):
        with zipfile.ZipFile(f, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr(_HEADER, text)
            for n, b in blobs.items():
                z.writestr(f"slaves/{n}.bin", b)

    atomic_write(path, write)
    return Path(path).stat().st_size


@dataclass
class Checkpoint:
    path: Path
    header: dict
    slaves: dict[str, bytes]

    @property
    def time(self) -> float:
        return float(self.header["time"])

    @property
    def step_count(self) -> int:
        return int(self.header["step_count"])

    @property
    def identity(self) -> dict:
        return self.header["identity"]

    @property
    def extra(self) -> dict:
        return self.header.get("extra", {})


#: the largest header and FMU state a checkpoint may carry (uncompressed), checked against
#: the zip's directory before anything is inflated: a small file that inflates to
#: gigabytes is refused at once
MAX_HEADER_BYTES = 16 << 20
MAX_STATE_BYTES = 256 << 20


def _member(z: zipfile.ZipFile, name: str, limit: int, bad: str) -> bytes:
    info = z.getinfo(name)
    if info.file_size > limit:
        raise CheckpointError(f"{bad} ({name} would inflate to {info.file_size} bytes; at "
                              f"most {limit} are read)")
    return z.read(info)


def read_checkpoint(path: str | Path) -> Checkpoint:
    """Read and verify ``path``: :class:`CheckpointError` (one line) if it is missing,
    damaged, or not a checkpoint of this format and version."""
    path = Path(path)
    bad = f"checkpoint {path} is damaged"
    try:
        with zipfile.ZipFile(path) as z:
            names = set(z.namelist())
            if _HEADER not in names:
                raise CheckpointError(f"{path} is not a crane-cosim checkpoint (no {_HEADER})")
            header = json.loads(_member(z, _HEADER, MAX_HEADER_BYTES, bad).decode("utf-8"))
            if not isinstance(header, dict) or header.get("format") != FORMAT:
                raise CheckpointError(f"{path} is not a crane-cosim checkpoint")
            if header.get("version") != VERSION:
                raise CheckpointError(f"checkpoint {path} has format version "
                                      f"{header.get('version')!r}; this crane-cosim reads "
                                      f"version {VERSION}")
            slaves = {}
            for n, info in header["slaves"].items():
                b = _member(z, info["member"], MAX_STATE_BYTES, bad)
                if len(b) != info["size"] or hashlib.sha256(b).hexdigest() != info["sha256"]:
                    raise CheckpointError(f"{bad} (the state of {n} fails its checksum)")
                slaves[n] = b
            for key in ("time", "step_count", "algorithm", "manipulators", "identity"):
                if key not in header:
                    raise CheckpointError(f"{bad} (no {key!r} in its header)")
            if not (isinstance(header["time"], (int, float)) and math.isfinite(header["time"])
                    and isinstance(header["step_count"], int)):
                raise CheckpointError(f"{bad} (its time or step count is not a number)")
    except CheckpointError:
        raise
    except FileNotFoundError:
        raise CheckpointError(f"no checkpoint {path}") from None
    except OSError as e:
        raise CheckpointError(f"cannot read checkpoint {path} ({e.strerror or e})") from None
    except (zipfile.BadZipFile, zipfile.LargeZipFile, EOFError, KeyError, TypeError,
            ValueError, AttributeError, NotImplementedError, RuntimeError) as e:
        # zlib.error is raised as zipfile's BadZipFile or as zlib.error (a subclass of
        # Exception): caught below
        raise CheckpointError(f"{bad} ({type(e).__name__}: {' '.join(str(e).split())})"
                              [:300]) from None
    except Exception as e:  # noqa: BLE001 - zlib.error and the like: still a damaged file
        raise CheckpointError(f"{bad} ({type(e).__module__}.{type(e).__name__}: "
                              f"{' '.join(str(e).split())})"[:300]) from None
    return Checkpoint(path, header, slaves)


def check_identity(ckpt: Checkpoint, identity: dict) -> None:
    """:class:`CheckpointError` naming the first difference between the checkpoint's
    identity and ``identity`` (the resuming run's)."""
    saved = ckpt.identity
    what = {"system": "another system", "components": "other FMUs (another system or build)",
            "parameters": "other parameters", "manipulators": "other manipulators (drives "
            "or faults)", "step": "another communication step",
            "start_time": "another start time"}
    for key in [k for k in what if k in saved or k in identity] + sorted(
            (set(saved) | set(identity)) - set(what)):
        d = _differs(saved.get(key), identity.get(key), f"{key}.")
        if d:
            raise CheckpointError(f"checkpoint {ckpt.path} is of {what.get(key, 'other options')}"
                                  f": {d}")


def restore_checkpoint(ex, ckpt: Checkpoint) -> None:
    """Put ``ex`` (initialized, of the same system: check the identity first) into the
    checkpoint's state."""
    h = ckpt.header
    if len(h["manipulators"]) != len(ex.manipulators):
        raise CheckpointError(f"checkpoint {ckpt.path} has {len(h['manipulators'])} "
                              f"manipulators' states; this run has "
                              f"{len(ex.manipulators)}")
    try:
        state = ex.deserialize_state(ckpt.time, h["algorithm"], ckpt.slaves, h["manipulators"])
    except ValueError as e:
        raise CheckpointError(f"checkpoint {ckpt.path}: {e}") from None
    try:
        ex.restore_state(state)
    except (ValueError, KeyError, TypeError) as e:
        raise CheckpointError(f"checkpoint {ckpt.path} does not fit this run ({e})") from None
    finally:
        ex.free_state(state)
    if ex.step_count != ckpt.step_count:
        raise CheckpointError(f"checkpoint {ckpt.path}: step count {ckpt.step_count} in the "
                              f"header, {ex.step_count} in the algorithm's state")
