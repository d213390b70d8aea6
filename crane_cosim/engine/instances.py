"""FMU instances kept across runs in one process: what an ensemble worker runs sample after
sample on.

An :class:`InstancePool` hands out :class:`~.slaves.FMUSlave` s by (FMU content, instance
name): a new one the first time, afterwards the one a finished run gave back, made new by
:meth:`~.slaves.FMUSlave.renew` -- ``fmi2Reset`` (``how="reset"``, the default) or freed and
instantiated again from the same unpacked folder (``how="reinstantiate"``). Either way the
FMU builds a new model object, every variable at its start value, in the Instantiated
state; what a run leaves behind (a refused step, its messages, its state) does not reach
the next run. ``tests/test_ensemble_reuse.py`` checks that runs on kept instances equal
runs in a fresh process each, bitwise, refusals included; ``bench/ensemble.py`` measures
the two ways.

An instance that cannot be renewed is freed and forgotten (the next run gets a new one).
:meth:`close` frees every kept instance. The pool knows nothing of what runs on the
instances: :meth:`~.execution.Execution.from_ssp` takes its slaves from a pool and
:meth:`~.execution.Execution.close` gives them back.
"""

from __future__ import annotations

from pathlib import Path

from .slaves import FMUSlave, SlaveError

__all__ = ["InstancePool", "RENEW"]

#: the ways to make a kept instance new (:meth:`FMUSlave.renew`)
RENEW = ("reset", "reinstantiate")


class InstancePool:
    """Kept FMU instances of one process (not shared between threads: one run at a time
    takes from it). ``how``: :data:`RENEW`."""

    def __init__(self, how: str = "reset"):
        if how not in RENEW:
            raise ValueError(f"instance renewal {how!r}: one of {RENEW}")
        self.how = how
        self._free: dict[tuple, list[FMUSlave]] = {}
        self._keys: dict[int, tuple] = {}         # id(slave) -> key, for those handed out
        self.made = self.renewed = self.dropped = 0

    @staticmethod
    def _key(name: str, fmu_path, logging: bool) -> tuple:
        from .unpack import file_digest

        return (file_digest(Path(fmu_path)), name, bool(logging))

    def take(self, name: str, fmu_path, logging: bool = True) -> FMUSlave:
        """An instance named ``name`` of the FMU ``fmu_path``, ready to be set up: a kept
        one renewed, else a new one."""
        key = self._key(name, fmu_path, logging)
        free = self._free.get(key)
        while free:
            slave = free.pop()
            try:
                slave.renew(self.how)
            except SlaveError:
                self.dropped += 1                 # closed by renew; make another
                continue
            self.renewed += 1
            self._keys[id(slave)] = key
            return slave
        slave = FMUSlave(name, fmu_path, logging=logging)
        self.made += 1
        self._keys[id(slave)] = key
        return slave

    def give(self, slave) -> None:
        """Take back an instance handed out by :meth:`take` (its run is over); anything
        else is closed."""
        key = self._keys.pop(id(slave), None)
        if key is None or not getattr(slave, "_alive", False):
            slave.close()
            return
        self._free.setdefault(key, []).append(slave)

    def kept(self) -> int:
        """Instances kept for the next run."""
        return sum(len(v) for v in self._free.values())

    def close(self) -> None:
        """Free every kept instance."""
        for slaves in self._free.values():
            for s in slaves:
                try:
                    s.close()
                except Exception:  # noqa: BLE001 - closing: nothing left to save
                    pass
        self._free.clear()

    def __enter__(self) -> "InstancePool":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
