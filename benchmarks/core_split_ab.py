"""The compiled SLOD core before and after a change, timed interleaved in one process.

Run (single-threaded, on a quiet machine if there is one)::

    OMP_NUM_THREADS=1 python benchmarks/core_split_ab.py --old 1ce0f3f \
        --out benchmarks/results/core_split_ab.json

``--old`` names a commit whose ``slodpy/_core/_cluster.pyx`` (with any
``_cluster*.pxi``/``.pxd`` beside it) is compiled here as a separately named
extension (``_cluster_old``, the flags of ``meson.build``: ``-O3``, OpenMP, the
same Cython directives); the installed ``slodpy._core._cluster`` is the new
one. Both cores get the same states (``ClusterIndex`` is built on either
class), and every workload alternates one round of the old core with one of
the new, so both see the same machine load. Reported per workload: the median
time of each arm (ms) and its 95th percentile, the median of the per-pair
ratios new / old, and whether both arms produced the same particle arrays
bit for bit.

Workloads: the ``benchmarks/bench_slod.py`` ones (one bookkeeping step, the
maintenance alone, a 0.5 % kill with the index following, a build from
scratch), the ``benchmarks/bench_motion.py`` members' passes (rigid, drift,
affine on the prefilled smoke scene) and one whole SLOD step of
``Simulation`` on the smoke and fountain scenes (as ``slod_speed_error.py``
steps them), builds over heaps of coincident particles (every cluster in
one kd leaf: the case the leaves' separate lists of full clusters are for),
and whole steps of the smoke at its coarsest rigid setting after a run at
fine clusters (the state a frame-rate controller leaves: many slots handed
out, few clusters alive; ``--only churn`` runs it alone, and it uses the
threads the run is given), and of the smoke with affine clusters whose
members spread (``--only spreading``: many clusters split every step), and
of the colliding galaxies under drift and affine motion (``--only galaxy``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import slodpy
import slodpy.slod.index as index_mod
from slodpy.log import provenance
from slodpy.slod import ClusterIndex, SLODLayer, SLODParams

sys.path.insert(0, str(Path(__file__).resolve().parent))
from old_build import compile_old_extension  # noqa: E402


def build_old_core(commit: str, workdir: Path):
    """Compile the core of ``commit`` as module ``_cluster_old``; return its HybridIndex."""
    mod = compile_old_extension(commit, "_cluster", workdir)
    old = mod.HybridIndex
    # counters the Python layer reads that an older core may lack read 0 there
    extra = {k: 0 for k in ("n_candidates",) if not hasattr(old, k)}

    def reduce_into(self, *args):
        # a core before the threaded refresh takes no thread count: it runs on one
        try:
            return old.reduce_into(self, *args)
        except TypeError:
            return old.reduce_into(self, *args[:8])

    extra["reduce_into"] = reduce_into
    if not hasattr(old, "add_and_maintain"):
        # a core before the batched insertion: the two calls it stands for
        def add_and_maintain(self, start, stop, pos, vel, mass, regions=None, batch=512):
            old.add_particles(self, start, stop, pos, vel, mass, regions)
            return old.maintain(self, pos, vel, mass)

        extra["add_and_maintain"] = add_and_maintain
    return type("HybridIndexOld", (old,), extra)


class core_class:  # noqa: N801  (a context manager used like a function)
    """Within the block, ClusterIndex builds its compiled index from ``cls``."""

    def __init__(self, cls):
        self.cls = cls

    def __enter__(self):
        self.saved = index_mod.HybridIndex
        index_mod.HybridIndex = self.cls

    def __exit__(self, *exc):
        index_mod.HybridIndex = self.saved


# -- workloads: make(cls) -> state; run(state) one timed round; arrays(state) to compare
BREADTH = 0.05
CLOUDS = {"sparse": (8.0, SLODParams(16, BREADTH, velocity_ratio=0.5, relative_angle=30.0)),
          "dense": (64.0, SLODParams(128, BREADTH, velocity_ratio=0.5, relative_angle=30.0))}


def _cloud(n, density, seed=0):
    rng = np.random.default_rng(seed)
    side = BREADTH * (n / density) ** (1 / 3)
    pos = rng.uniform(0.0, side, (n, 3))
    vel = np.array([1.0, 0.3, 0.5]) + rng.normal(0.0, 0.05, (n, 3))
    return pos, vel, rng.uniform(0.5, 1.5, n)


def _drift(idx, pos, vel, mass, dt):
    """bench_slod's stand-in engine step: reduce, every cluster drifts, rigid scatter."""
    core = idx._core
    core.reduce(pos, vel, mass)
    order = idx.order
    cp = core.slot_pos()[order]
    cv = core.slot_vel()[order]
    cp += dt * cv
    core.scatter(order, cp, cv, pos, vel, 1)


def bookkeeping(n, cloud):
    def make():
        pos, vel, mass = _cloud(n, CLOUDS[cloud][0])
        return dict(idx=ClusterIndex.build(CLOUDS[cloud][1], pos, vel, mass), pos=pos,
                    vel=vel, mass=mass)

    def run(s):  # returns the start of the timed part: here the whole step
        t = time.perf_counter()
        _drift(s["idx"], s["pos"], s["vel"], s["mass"], 0.02 * BREADTH)
        s["idx"].maintain(s["pos"], s["vel"], s["mass"])
        return t

    return make, run, lambda s: (s["pos"], s["vel"], s["idx"].labels)


def maintenance(n, cloud):
    make, _, arrays = bookkeeping(n, cloud)

    def run(s):  # returns the start of the timed part: the maintenance after the drift
        _drift(s["idx"], s["pos"], s["vel"], s["mass"], 0.02 * BREADTH)
        t = time.perf_counter()
        s["idx"].maintain(s["pos"], s["vel"], s["mass"])
        return t

    return make, run, arrays


def kill(n):
    def make():
        pos, vel, mass = _cloud(n, CLOUDS["dense"][0], seed=1)
        p = slodpy.ParticleSet(pos, vel, mass, capacity=n + n // 10)
        return dict(p=p, layer=SLODLayer(CLOUDS["dense"][1], p), rng=np.random.default_rng(2))

    def run(s):
        p, layer, rng = s["p"], s["layer"], s["rng"]
        if p.n < n:
            pos, vel, mass = _cloud(n - p.n, CLOUDS["dense"][0], seed=int(rng.integers(1 << 30)))
            layer.on_emit(p.emit(pos, vel, mass))
        dead = rng.choice(p.n, size=int(0.005 * p.n), replace=False)
        t = time.perf_counter()
        layer.on_kill(p.kill(dead))
        return t

    return make, run, lambda s: (s["p"].pos, s["p"].ids, s["layer"].index.labels)


def build(n):
    def make():
        pos, vel, mass = _cloud(n, CLOUDS["sparse"][0])
        return dict(pos=pos, vel=vel, mass=mass)

    def run(s):
        t = time.perf_counter()
        s["idx"] = ClusterIndex.build(CLOUDS["sparse"][1], s["pos"], s["vel"], s["mass"])
        return t

    return make, run, lambda s: (s["idx"].labels, s["idx"].com_pos)


def heap(n, k):
    """A build over ``n`` coincident particles at size ``k``: one leaf holds every cluster."""
    def make():
        return dict(pos=np.full((n, 3), 0.3), vel=np.zeros((n, 3)), mass=np.ones(n))

    def run(s):
        t = time.perf_counter()
        s["idx"] = ClusterIndex.build(SLODParams(k, 0.5), s["pos"], s["vel"], s["mass"])
        return t

    return make, run, lambda s: (np.sort(s["idx"].sizes), s["idx"].com_pos)


def members_pass(n, arm):
    def make():
        sim = slodpy.scenes.build("smoke", n=n, seed=0, prefill=True)
        sim.slod = SLODParams(64, 0.5, velocity_ratio=0.3, relative_angle=60.0, rest_speed=0.1)
        layer = sim._slod
        order = layer.index.order
        jx = np.random.default_rng(0).normal(scale=0.1, size=(order.size, 3, 3))
        return dict(core=layer.index._core, order=order, p=sim.particles,
                    cp=layer.index.com_pos, cv=layer.index.com_vel, jx=jx,
                    none=np.zeros((1, 3, 3)))

    def run(c):
        t = time.perf_counter()
        pos, vel, _ = c["p"]._state()  # writable: the pass moves the particles in place
        if arm == "rigid":
            c["core"].scatter(c["order"], c["cp"], c["cv"], pos, vel, 1)
        elif arm == "drift":
            c["core"].scatter_motion(c["order"], c["cp"], c["cv"], pos, vel, 1, 1 / 30,
                                     1.0, 1 / 30, 0.5 / 900, c["none"], c["none"], False)
        else:
            c["core"].scatter_motion(c["order"], c["cp"], c["cv"], pos, vel, 2, 1 / 30,
                                     0.977, 0.0329, 5.5e-4, c["jx"], c["none"], False)
        return t

    return make, run, lambda c: (c["p"].pos, c["p"].vel)


def whole_steps(setup):
    """A workload of whole ``Simulation.step`` calls on the simulation ``setup()`` makes."""
    def make():
        return dict(sim=setup())

    def run(s):
        t = time.perf_counter()
        s["sim"].step()
        return t

    return make, run, lambda s: (s["sim"].particles.pos, s["sim"].particles.vel,
                                 s["sim"].particles.ids)


def sim_step(scene, n, motion):
    def setup():
        sim = slodpy.scenes.build(scene, n=n, seed=0, prefill=True)
        sim.slod = SLODParams(128 if scene == "smoke" else 64, 0.6 if scene == "smoke" else 0.25,
                              velocity_ratio=0.3 if scene == "smoke" else 0.5,
                              relative_angle=60.0 if scene == "smoke" else 30.0,
                              rest_speed=0.1 if scene == "smoke" else 0.05, motion=motion)
        return sim

    return whole_steps(setup)


def churned_smoke(n):
    """The smoke after a controller-like history: fine clusters first (many slots
    handed out), then the coarsest rigid setting, whole steps timed there."""
    def setup():
        sim = slodpy.scenes.build("smoke", n=n, seed=0, prefill=True)
        sim.slod = SLODParams(8, 0.3, velocity_ratio=0.3, relative_angle=60.0,
                              rest_speed=0.1, motion="rigid")
        for _ in range(10):  # about 180 000 clusters: slots handed out stay under n / 4
            sim.step()
        sim.slod = SLODParams(1024, 16.0, velocity_ratio=0.05, relative_angle=90.0,
                              rest_speed=0.1, motion="rigid")
        for _ in range(60):
            sim.step()
        return sim

    return whole_steps(setup)


def spreading_smoke(n):
    """The smoke with affine clusters after 100 steps (background K=512, B=1, the
    source at K=64, B=0.4): the turbulence spreads the clusters' members, and a
    fifth of the clusters is split every step."""
    def setup():
        from slodpy.slod import Box, Region, RegionSet

        sim = slodpy.scenes.build("smoke", n=n, seed=0, prefill=True)
        tests = dict(velocity_ratio=0.3, relative_angle=60.0, rest_speed=0.1)
        rs = RegionSet(SLODParams(512, 1.0, **tests))
        rs.add(Region(Box((0.0, 0.0, 0.4), (1.0, 1.0, 0.5)), SLODParams(64, 0.4, **tests),
                      "source"))
        sim.slod = rs
        for _ in range(100):
            sim.step()
        return sim

    return whole_steps(setup)


def galaxy_steps(n, k, b, motion):
    """The colliding galaxies under SLOD (``benchmarks/fidelity.py``'s galaxy settings),
    after 10 steps: their members spread and a few clusters are split every step."""
    def setup():
        sim = slodpy.scenes.build("galaxy", n=n, seed=0)
        sim.slod = SLODParams(k, b, velocity_ratio=0.01, relative_angle=180.0,
                              mass_ratio=float("inf"), motion=motion)
        for _ in range(10):
            sim.step()
        return sim

    return whole_steps(setup)


def workloads(quick):
    sizes = [100_000] if quick else [100_000, 1_000_000]
    out = {}
    for n in sizes:
        for cloud in CLOUDS:
            out[f"bench_slod bookkeeping {cloud} n={n:.0e}"] = (bookkeeping(n, cloud), 12)
            out[f"bench_slod maintenance {cloud} n={n:.0e}"] = (maintenance(n, cloud), 12)
        out[f"bench_slod build sparse n={n:.0e}"] = (build(n), 4)
        for arm in ("rigid", "drift", "affine"):
            out[f"bench_motion members pass {arm} smoke n={n:.0e}"] = (members_pass(n, arm), 20)
    out[f"bench_slod kill 0.5% dense n={sizes[-1]:.0e}"] = (kill(sizes[-1]), 10)
    for n in (20_000, 80_000):
        out[f"coincident heap build K=8 n={n:.0e}"] = (heap(n, 8), 4)
    for scene, motion in (("smoke", "rigid"), ("smoke", "affine"), ("fountain", "rigid")):
        out[f"Simulation.step {scene} {motion} n=1e+05"] = (sim_step(scene, 100_000, motion), 12)
    n = sizes[-1]
    out[f"Simulation.step smoke rigid coarse after churn n={n:.0e}"] = (churned_smoke(n), 64)
    out[f"Simulation.step smoke affine spreading n={n:.0e}"] = (spreading_smoke(n), 16)
    for k, b, motion in ((8192, 4.0, "drift"), (2048, 2.0, "affine")):
        out[f"Simulation.step galaxy {motion} K={k} B={b} n={n:.0e}"] = (
            galaxy_steps(n, k, b, motion), 12)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--old", required=True, help="commit of the core to compare against")
    ap.add_argument("--out", type=Path, help="JSON results file")
    ap.add_argument("--quick", action="store_true", help="1e5 only")
    ap.add_argument("--repeat", type=int, default=1, help="whole passes over the workloads")
    ap.add_argument("--only", help="run only the workloads whose name holds this text")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        old_cls = build_old_core(args.old, Path(tmp))
        new_cls = index_mod.HybridIndex
        results = {}
        for rep in range(args.repeat):
            for name, ((make, run, arrays), rounds) in workloads(args.quick).items():
                if args.only and args.only not in name:
                    continue
                states = {}
                for arm, cls in (("old", old_cls), ("new", new_cls)):
                    with core_class(cls):
                        states[arm] = make()
                times = {"old": [], "new": []}
                for r in range(rounds + 1):  # round 0 warms up
                    for arm in (("old", "new") if r % 2 else ("new", "old")):
                        with core_class(old_cls if arm == "old" else new_cls):
                            t0 = run(states[arm])
                            dt = time.perf_counter() - t0
                        if r:
                            times[arm].append(dt)
                same = all(np.array_equal(a, b) for a, b in
                           zip(arrays(states["old"]), arrays(states["new"]), strict=True))
                ratios = np.array(times["new"]) / np.array(times["old"])
                row = results.setdefault(name, {"old_ms": [], "new_ms": [], "ratio": [],
                                                "old_p95_ms": [], "new_p95_ms": [],
                                                "bit_identical": True})
                for arm in ("old", "new"):
                    row[f"{arm}_ms"].append(1e3 * float(np.median(times[arm])))
                    row[f"{arm}_p95_ms"].append(1e3 * float(np.percentile(times[arm], 95)))
                row["ratio"].append(float(np.median(ratios)))
                row["bit_identical"] &= bool(same)
                print(f"[{rep}] {name:48s} old {row['old_ms'][-1]:9.3f} ms  new "
                      f"{row['new_ms'][-1]:9.3f} ms  new/old {row['ratio'][-1]:.3f}  "
                      f"same={same}", flush=True)
                del states
            out = {"provenance": provenance(), "old_commit": args.old,
                   "command": (f"OMP_NUM_THREADS={os.environ['OMP_NUM_THREADS']} "
                               if os.environ.get("OMP_NUM_THREADS") else "") +
                              "python benchmarks/core_split_ab.py " +
                              " ".join(argv if argv is not None else sys.argv[1:]),
                   "note": "ratio = median over interleaved round pairs of new / old time; "
                           "one entry per --repeat pass", "passes": rep + 1,
                   "workloads": results}
            if args.out:  # after every pass: a pass cut short keeps the ones before
                args.out.parent.mkdir(parents=True, exist_ok=True)
                args.out.write_text(json.dumps(out, indent=1) + "\n")
    return out


if __name__ == "__main__":
    main()
