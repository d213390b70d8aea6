"""What a real-time test bench asks of the operating system (issue 27): a CPU affinity
(``--cpu LIST``), the SCHED_FIFO scheduling class (``--rt-priority N``) and memory locked in
RAM (``--lock-memory``), for ``crane-cosim hil`` and ``crane-cosim controller``; and what
was in force, for the statistics JSON.

:func:`prepare` checks all three before anything binds or loads, sets the affinity and
the memory lock on every thread of the process (threads started later inherit them from
the thread that starts them) and probes SCHED_FIFO; :func:`enter` sets SCHED_FIFO on every
thread when the real-time part begins (the bench: after initialisation, right before the
first frame; the controller: at once), :func:`leave` resets it after (the report and the
plot run in the normal class). What the system does not permit is refused with one line
(:class:`ValueError`: the CLI's exit status 2) -- never a silent run without what was asked
for:

* ``--cpu``: ``os.sched_setaffinity``; a CPU that is not available to the process (not
  online, outside its cgroup's cpuset or the inherited affinity) is refused.
* ``--rt-priority N``: ``os.sched_setscheduler(SCHED_FIFO, N)``, ``1 <= N <= 99``; it needs
  CAP_SYS_NICE or an ``RLIMIT_RTPRIO`` of at least ``N`` (``ulimit -r``). The kernel's RT
  throttling (``/proc/sys/kernel/sched_rt_runtime_us``, 950000 of 1000000 by default) still
  leaves other tasks 5 % of each second, recorded beside.
* ``--lock-memory``: ``mlockall(MCL_CURRENT | MCL_FUTURE)`` through ctypes (no page fault to
  disk in a frame); it needs CAP_IPC_LOCK or an ``RLIMIT_MEMLOCK`` (``ulimit -l``) above the
  process's size.

:func:`in_force` reads back what the kernel reports for the calling thread (policy,
priority, affinity, whether memory is locked: ``VmLck`` of ``/proc/self/status``), whether
or not anything was asked for. :func:`host` and :func:`iso_now` are the statistics' host and
times.
"""

from __future__ import annotations

import datetime
import os
import platform
import sys

__all__ = ["RealtimeOptions", "parse_cpu_list", "prepare", "enter", "leave", "apply",
           "in_force", "host", "iso_now"]

MCL_CURRENT, MCL_FUTURE = 1, 2


class RealtimeOptions:
    """``cpu`` (a set of CPU numbers or None), ``rt_priority`` (int or None),
    ``lock_memory`` (bool)."""

    __slots__ = ("cpu", "rt_priority", "lock_memory")

    def __init__(self, cpu=None, rt_priority=None, lock_memory=False):
        self.cpu = None if cpu is None else sorted(set(cpu))
        self.rt_priority = rt_priority
        self.lock_memory = bool(lock_memory)

    def asked(self) -> bool:
        return self.cpu is not None or self.rt_priority is not None or self.lock_memory

    def as_dict(self) -> dict:
        return {"cpu": self.cpu, "rt_priority": self.rt_priority,
                "lock_memory": self.lock_memory}


def parse_cpu_list(text) -> list[int]:
    """``"1"``, ``"0,2"``, ``"0-3,6"`` -> sorted CPU numbers; ValueError (one line)."""
    cpus: set[int] = set()
    for part in str(text).split(","):
        part = part.strip()
        if not part:
            continue
        lo, sep, hi = part.partition("-")
        try:
            a = int(lo)
            b = int(hi) if sep else a
        except ValueError:
            raise ValueError(f"--cpu {text!r}: {part!r} is not a CPU number or range "
                             "(e.g. 1 or 0,2 or 0-3)") from None
        if a < 0 or b < a:
            raise ValueError(f"--cpu {text!r}: bad range {part!r}")
        cpus.update(range(a, b + 1))
    if not cpus:
        raise ValueError(f"--cpu {text!r}: no CPU named")
    return sorted(cpus)


def _tasks() -> list[int]:
    """Thread ids of this process (0: the calling thread, where /proc is missing)."""
    try:
        return sorted(int(t) for t in os.listdir("/proc/self/task"))
    except OSError:
        return [0]


def _check(opts: RealtimeOptions) -> None:
    if opts.cpu is not None:
        if not hasattr(os, "sched_setaffinity"):
            raise ValueError("--cpu: CPU affinity is not supported on this system")
        allowed = os.sched_getaffinity(0)
        bad = [c for c in opts.cpu if c not in allowed]
        if bad:
            raise ValueError(f"--cpu {','.join(map(str, opts.cpu))}: CPU {bad} not available "
                             f"to this process (available: "
                             f"{','.join(map(str, sorted(allowed)))})")
    if opts.rt_priority is not None:
        if not hasattr(os, "SCHED_FIFO"):
            raise ValueError("--rt-priority: SCHED_FIFO is not supported on this system")
        lo, hi = os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(
            os.SCHED_FIFO)
        n = opts.rt_priority
        if not isinstance(n, int) or not lo <= n <= hi:
            raise ValueError(f"--rt-priority {n!r}: must be an integer {lo}..{hi}")


def prepare(opts: RealtimeOptions) -> None:
    """What is checked and set before anything binds or loads: the options' values, the
    permission for SCHED_FIFO (set and at once reset, so set-up and initialisation run in
    the normal class), the locked memory and the affinity of every thread. ValueError (one
    line) for what is not permitted or not possible (what was set before the refusal stays:
    the process is about to exit)."""
    _check(opts)
    if opts.rt_priority is not None:
        _set_policy(opts.rt_priority, [0])           # the probe: refused here, or ...
        _set_policy(None, [0])                       # ... back to SCHED_OTHER until enter()
    if opts.lock_memory:
        _mlockall()
    if opts.cpu is not None:
        for tid in _tasks():
            try:
                os.sched_setaffinity(tid, opts.cpu)
            except ProcessLookupError:       # a thread that ended meanwhile
                continue
            except OSError as e:
                raise ValueError(f"--cpu {','.join(map(str, opts.cpu))}: cannot set the CPU "
                                 f"affinity ({e.strerror})") from None


def enter(opts: RealtimeOptions) -> None:
    """SCHED_FIFO at ``opts.rt_priority`` for every thread of the process (nothing without
    ``--rt-priority``): the real-time part begins."""
    if opts.rt_priority is not None:
        _set_policy(opts.rt_priority, _tasks())


def leave(opts: RealtimeOptions) -> None:
    """Back to SCHED_OTHER after the real-time part (the report, the plot)."""
    if opts.rt_priority is not None:
        _set_policy(None, _tasks())


def apply(opts: RealtimeOptions) -> dict:
    """:func:`prepare` and :func:`enter` at once (the controller); :func:`in_force`."""
    prepare(opts)
    enter(opts)
    return in_force(opts)


def _set_policy(n, tids) -> None:
    """SCHED_FIFO at priority ``n`` (None: SCHED_OTHER) for the threads ``tids``."""
    policy, param = (os.SCHED_OTHER, 0) if n is None else (os.SCHED_FIFO, n)
    for tid in tids:
        try:
            os.sched_setscheduler(tid, policy, os.sched_param(param))
        except ProcessLookupError:
            continue
        except PermissionError:
            raise ValueError(
                f"--rt-priority {n}: SCHED_FIFO not permitted (needs CAP_SYS_NICE, e.g. "
                f"root, or `ulimit -r` >= {n}; it is {_rlimit('RLIMIT_RTPRIO')})") from None
        except OSError as e:
            raise ValueError(f"--rt-priority {n}: cannot set SCHED_FIFO "
                             f"({e.strerror})") from None


def _rlimit(name) -> str:
    try:
        import resource

        soft = resource.getrlimit(getattr(resource, name))[0]
    except (ImportError, AttributeError, OSError, ValueError):
        return "unknown"
    return "unlimited" if soft == getattr(resource, "RLIM_INFINITY", -1) else str(soft)


def _mlockall() -> None:
    import ctypes
    import ctypes.util

    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
        fn = libc.mlockall
    except (OSError, AttributeError):
        raise ValueError("--lock-memory: mlockall is not available on this system") from None
    if fn(MCL_CURRENT | MCL_FUTURE) != 0:
        err = ctypes.get_errno()
        lim = _rlimit("RLIMIT_MEMLOCK")
        raise ValueError(f"--lock-memory: mlockall failed ({os.strerror(err)}; needs "
                         f"CAP_IPC_LOCK, e.g. root, or `ulimit -l` above the process's size; "
                         f"it is {lim if lim in ('unlimited', 'unknown') else f'{lim} B'})")


def _status_kb(key) -> int | None:
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(key + ":"):
                    return int(line.split()[1])
    except (OSError, ValueError, IndexError):
        pass
    return None


def _policy_name(p) -> str:
    for name in ("SCHED_OTHER", "SCHED_FIFO", "SCHED_RR", "SCHED_BATCH", "SCHED_IDLE",
                 "SCHED_DEADLINE"):
        if getattr(os, name, None) == p:
            return name
    return str(p)


def _read(path) -> str | None:
    try:
        with open(path) as f:
            return f.read().strip()
    except OSError:
        return None


def in_force(opts: RealtimeOptions | None = None) -> dict:
    """What the kernel reports for the calling thread now, and what was asked
    (``requested``)."""
    d: dict = {"requested": (opts or RealtimeOptions()).as_dict()}
    if hasattr(os, "sched_getscheduler"):
        d["policy"] = _policy_name(os.sched_getscheduler(0))
        d["priority"] = os.sched_getparam(0).sched_priority
    if hasattr(os, "sched_getaffinity"):
        d["affinity"] = sorted(os.sched_getaffinity(0))
    lck = _status_kb("VmLck")
    d["memory_locked_kb"] = lck
    d["memory_locked"] = bool(opts and opts.lock_memory) and lck is not None and lck > 0
    rt = _read("/proc/sys/kernel/sched_rt_runtime_us")
    d["sched_rt_runtime_us"] = int(rt) if rt and rt.lstrip("-").isdigit() else None
    return d


def host() -> dict:
    """The machine the statistics were taken on."""
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None
    try:
        load = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        load = None
    return {"system": platform.system(), "kernel": platform.release(),
            "machine": platform.machine(), "cpu_count": os.cpu_count(),
            "cpus_available": cpus, "cpu_model": _cpu_model(),
            "isolated_cpus": _read("/sys/devices/system/cpu/isolated") or "",
            "python": platform.python_version(),
            "python_implementation": platform.python_implementation(),
            "load_average": load, "executable": sys.executable}


def _cpu_model() -> str | None:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or None


def iso_now() -> str:
    """The time now, ISO 8601 in UTC with microseconds."""
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="microseconds")
