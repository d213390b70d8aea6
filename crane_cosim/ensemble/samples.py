"""Samples of a sweep: the spec's variations expanded, each with a stable id.

Expansion order (the order of the results table): the cartesian product of ``[grid]`` (keys
in the spec's order, the last key fastest), then for each the ``[lhs]`` points
(``scipy.stats.qmc.LatinHypercube`` with the spec's seed, scaled to the bounds), then for
each the ``[seeds]``.

The sample id is the first 16 hex digits of a SHA-256 over the canonical JSON of everything
that determines the run: every parameter value of every component (the parameter set, the
fixed and the varied overrides and the seed), the drive profiles, the stop time and step, and
the FMUs' identity (each FMU's GUID and the SHA-256 of its file). The same sample of the
same FMUs has the same id in any spec, process or machine; a rebuilt FMU gives new ids.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import xml.etree.ElementTree as ET
import zipfile

from .spec import SEED_KEY, Spec

__all__ = ["expand", "fmu_identity", "sample_id"]


def fmu_identity(system) -> dict[str, dict[str, str]]:
    """``{component: {"guid": ..., "sha256": ...}}`` of the system's FMUs."""
    out = {}
    for name, comp in sorted(system.components.items()):
        h = hashlib.sha256()
        with open(comp.fmu, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
        with zipfile.ZipFile(comp.fmu) as z:
            guid = ET.fromstring(z.read("modelDescription.xml")).get("guid")
        out[name] = {"guid": guid, "sha256": h.hexdigest()}
    return out


def sample_id(parameters: dict, drives: dict, stop: float, step: float,
              fmus: dict) -> str:
    """The stable id of a run: see the module docstring."""
    doc = {"parameters": {c: dict(sorted(v.items())) for c, v in sorted(parameters.items())},
           "drives": dict(sorted(drives.items())), "stop": float(stop), "step": float(step),
           "fmus": fmus}
    text = json.dumps(doc, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _lhs_points(spec: Spec) -> list[dict]:
    if spec.lhs is None:
        return [{}]
    from scipy.stats import qmc

    keys = list(spec.lhs.bounds)
    lo = [spec.lhs.bounds[k][0] for k in keys]
    hi = [spec.lhs.bounds[k][1] for k in keys]
    try:
        sampler = qmc.LatinHypercube(d=len(keys), rng=spec.lhs.seed)
    except TypeError:                              # scipy < 1.15 names it seed
        sampler = qmc.LatinHypercube(d=len(keys), seed=spec.lhs.seed)
    pts = qmc.scale(sampler.random(spec.lhs.n), lo, hi)
    return [{k: float(p[i]) for i, k in enumerate(keys)} for p in pts]


def expand(spec: Spec, system, fmus: dict) -> list[dict]:
    """The samples of a validated ``spec`` on ``system``: dicts (picklable, what a worker
    runs) with ``id``, ``values`` (varied key -> value), ``seed``, ``overrides`` (every
    override of the run), ``scenario``, ``parameter_set``, ``drives``, ``stop``, ``step``."""
    from ..app.names import system_name
    from ..app.scenarios import SCENARIOS

    comps = list(system.components)
    sc = SCENARIOS[spec.scenario] if spec.scenario else None
    pset = spec.parameter_set or (sc.parameter_set if sc else None)
    base = {c: dict(v) for c, v in (system.parameters(pset).items()
                                    if pset or system.default_parameter_set else [])}
    for c in system.components:
        base.setdefault(c, {})
    drives = {**({f"{sc.driven}.{k}": str(v) for k, v in sc.drives.items()} if sc else {}),
              **spec.drives}
    keys = list(spec.grid)
    combos = [dict(zip(keys, vals)) for vals in itertools.product(*spec.grid.values())] \
        if keys else [{}]
    seeds = spec.seeds if spec.seeds is not None else [None]
    out, seen = [], set()
    for combo in combos:
        for point in _lhs_points(spec):
            for seed in seeds:
                values = {**combo, **point}
                over = {**spec.fixed, **values}
                if seed is not None:
                    over[SEED_KEY] = seed
                params = {c: dict(v) for c, v in base.items()}
                for k, v in over.items():
                    comp, _, var = system_name(k, comps).partition(".")
                    params[comp][var] = v
                comp, _, var = system_name(SEED_KEY, comps).partition(".")
                run_seed = params.get(comp, {}).get(var)
                sid = sample_id(params, drives, spec.stop, spec.step, fmus)
                if sid in seen:
                    continue                       # e.g. a grid value equal to the set's
                seen.add(sid)
                out.append({"id": sid, "values": values, "seed": run_seed, "overrides": over,
                            "scenario": spec.scenario, "parameter_set": spec.parameter_set,
                            "drives": {k: v for k, v in spec.drives.items()},
                            "stop": spec.stop, "step": spec.step})
    return out
