"""The run state's long-run distribution: counted visits to discrete cells of state.

A cell is a triple (hill phase ``x = 3 theta_car mod 2 pi``, car angle
``phi`` wrapped to [-pi, pi), rate ``phi'`` clipped to [-v_max, v_max]).
Long simulations of many cars at constant platform speed count their visits,
and ``P_i = count_i / sum_j count_j``. The counts are kept in ``n_chunks``
equal slices of simulated time, so convergence is measured from the same run:
the L1 distance between the distributions of the first and second half of the
first ``m`` chunks, for growing ``m``.

On re-entry the hill phase is known exactly from the schedule, so a state is
drawn from the conditional ``P(phi, phi' | x bin)``: a cell with probability
proportional to its count, then a uniform point inside it.
"""

from __future__ import annotations

import json
import os

import h5py
import numpy as np

from slodpy import _validate as V
from slodpy.culling.tiltawhirl import Schedule, TiltAWhirl, TiltParams

__all__ = ["StateDistribution", "build_distribution", "load_or_build"]

_FORMAT = 1


def _wrap(x):
    return x - 2 * np.pi * np.floor((x + np.pi) / (2 * np.pi))


class StateDistribution:
    """Visit counts over (hill phase, phi, phi') cells, with sampling and HDF5 storage.

    Parameters
    ----------
    chunks : ndarray, shape (n_chunks, n_x, n_phi, n_v)
        Visit counts, per slice of simulated time.
    v_max : float
        Rate range of the cells, rad/s (``phi'`` in [-v_max, v_max]).
    meta : dict, optional
        How it was built (parameters, duration, seed).
    extras : dict of str to ndarray, optional
        Further arrays stored with it (e.g. decay-start energies).

    Attributes
    ----------
    counts : ndarray, shape (n_x, n_phi, n_v)
        Total counts.
    P : ndarray, shape (n_x, n_phi, n_v)
        ``counts / counts.sum()``.
    """

    def __init__(self, chunks, v_max: float, meta: dict | None = None, extras=None):
        c = np.asarray(chunks, dtype=np.float64)
        if c.ndim != 4:
            raise ValueError(f"chunks must have shape (n_chunks, n_x, n_phi, n_v), got {c.shape}")
        V.check_finite(c, "chunks")
        if np.any(c < 0) or not c.sum() > 0:
            raise ValueError("chunks must be non-negative counts with a positive total")
        self.chunks = c
        self.v_max = V.positive(v_max, "v_max")
        self.meta = dict(meta or {})
        self.extras = {str(k): np.asarray(v) for k, v in (extras or {}).items()}
        self.counts = c.sum(axis=0)
        self.P = self.counts / self.counts.sum()
        n_x, n_phi, n_v = self.counts.shape
        self.x_edges = np.linspace(0.0, 2 * np.pi, n_x + 1)
        self.phi_edges = np.linspace(-np.pi, np.pi, n_phi + 1)
        self.v_edges = np.linspace(-self.v_max, self.v_max, n_v + 1)
        row = self.counts.reshape(n_x, -1)
        tot = row.sum(axis=1, keepdims=True)
        # rows never visited fall back on the marginal over hill phase
        marg = row.sum(axis=0) / row.sum()
        cond = np.where(tot > 0, row / np.where(tot > 0, tot, 1.0), marg[None, :])
        cdf = np.cumsum(cond, axis=1)
        cdf[:, -1] = 1.0
        #: each hill-phase bin's cumulative cell probabilities, (n_x, n_phi * n_v)
        self.cdf_rows = np.ascontiguousarray(cdf)
        self._cdf = (cdf + np.arange(n_x)[:, None]).ravel()

    @property
    def shape(self) -> tuple:
        """``(n_x, n_phi, n_v)``."""
        return self.counts.shape

    def cell_index(self, x, phi, dphi):
        """Cell indices ``(ix, iphi, iv)`` of states (arrays of equal shape)."""
        n_x, n_phi, n_v = self.shape
        ix = np.floor(np.mod(x, 2 * np.pi) / (2 * np.pi) * n_x).astype(np.int64)
        ip = np.floor((_wrap(phi) + np.pi) / (2 * np.pi) * n_phi).astype(np.int64)
        iv = np.floor((np.clip(dphi, -self.v_max, self.v_max) + self.v_max)
                      / (2 * self.v_max) * n_v).astype(np.int64)
        return (np.clip(ix, 0, n_x - 1), np.clip(ip, 0, n_phi - 1), np.clip(iv, 0, n_v - 1))

    def sample(self, x, rng) -> tuple[np.ndarray, np.ndarray]:
        """Draw ``(phi, phi')`` for cars at hill phases ``x`` (rad, any shape).

        Parameters
        ----------
        x : array_like
            ``3 theta_car`` (rad; wrapped here).
        rng : numpy.random.Generator

        Returns
        -------
        phi, dphi : ndarray, shape of ``x``
            Angles (rad, in [-pi, pi)) and rates (rad/s).
        """
        x = np.asarray(x, dtype=np.float64)
        n_x, n_phi, n_v = self.shape
        ix = self.cell_index(x, np.zeros_like(x), np.zeros_like(x))[0].ravel()
        u = rng.random(ix.size)
        k = np.searchsorted(self._cdf, ix + u, side="right") - ix * (n_phi * n_v)
        k = np.clip(k, 0, n_phi * n_v - 1)
        ip, iv = np.divmod(k, n_v)
        jitter = rng.random((2, ix.size))
        phi = self.phi_edges[ip] + jitter[0] * (2 * np.pi / n_phi)
        dphi = self.v_edges[iv] + jitter[1] * (2 * self.v_max / n_v)
        return phi.reshape(x.shape), dphi.reshape(x.shape)

    def convergence(self) -> tuple[np.ndarray, np.ndarray]:
        """L1 distance between the first and second half of the first ``m`` chunks.

        Returns
        -------
        fraction : ndarray
            ``m / n_chunks`` for even ``m`` (share of the whole run used).
        l1 : ndarray
            ``sum_i |P_first,i - P_second,i|`` (0 = identical, 2 = disjoint).
        """
        k = self.chunks.shape[0]
        ms = np.arange(2, k + 1, 2)
        out = []
        for m in ms:
            a = self.chunks[: m // 2].sum(axis=0)
            b = self.chunks[m // 2: m].sum(axis=0)
            out.append(float(np.abs(a / a.sum() - b / b.sum()).sum()))
        return ms / k, np.array(out)

    # -- storage -----------------------------------------------------------------
    def save(self, path) -> None:
        """Write to an HDF5 file (``/chunks``, attributes ``v_max``, ``meta`` JSON)."""
        with h5py.File(os.fspath(path), "w") as f:
            f.attrs["kind"] = "slodpy.culling.distribution"
            f.attrs["format"] = _FORMAT
            f.attrs["v_max"] = self.v_max
            f.attrs["meta"] = json.dumps(self.meta, sort_keys=True)
            f.create_dataset("chunks", data=self.chunks, compression="gzip")
            fr, l1 = self.convergence()
            f.create_dataset("convergence_fraction", data=fr)
            f.create_dataset("convergence_l1", data=l1)
            for k, v in self.extras.items():
                f.create_dataset(f"extras/{k}", data=v)

    @classmethod
    def load(cls, path) -> StateDistribution:
        """Read a file written by :meth:`save`; ValueError if it is not one."""
        with h5py.File(os.fspath(path), "r") as f:
            if f.attrs.get("kind") != "slodpy.culling.distribution":
                raise ValueError(f"{os.fspath(path)} is not a slodpy culling distribution file")
            extras = {k: v[...] for k, v in f["extras"].items()} if "extras" in f else {}
            return cls(f["chunks"][...], float(f.attrs["v_max"]), json.loads(f.attrs["meta"]),
                       extras)


def build_distribution(params: TiltParams | None = None, *, n_rides: int = 64,
                       duration: float = 2000.0, transient: float = 100.0, h: float = 1 / 30,
                       sample_every: int = 3, bins=(24, 36, 24), v_max: float = 3.0,
                       n_chunks: int = 16, seed: int = 0, threads: int | None = None,
                       progress: bool | None = None) -> StateDistribution:
    """Simulate the run state for a long time and count visits to cells of state.

    Parameters
    ----------
    params : TiltParams, optional
    n_rides : int, default 64
        Rides simulated together (``n_rides * n_cars`` independent cars).
    duration : float, default 2000
        Simulated time counted, s (after ``transient``).
    transient : float, default 100
        Time discarded first, s.
    h : float, default 1/30
        Integrator step, s.
    sample_every : int, default 3
        Count a visit every this many steps.
    bins : (int, int, int), default (24, 36, 24)
        Cells in hill phase, phi and phi'.
    v_max : float, default 3
        Rate range, rad/s.
    n_chunks : int, default 16
        Slices of the run kept apart for the convergence measure (even, >= 2).
    seed : int
    progress : bool, optional
        tqdm bar (default: on a terminal, unless SLODPY_NO_PROGRESS is set).

    Returns
    -------
    StateDistribution
    """
    from slodpy.culling._progress import bar

    params = params if params is not None else TiltParams()
    n_rides = V.integer(n_rides, "n_rides", minimum=1)
    duration = V.positive(duration, "duration")
    h = V.positive(h, "h")
    sample_every = V.integer(sample_every, "sample_every", minimum=1)
    n_chunks = V.integer(n_chunks, "n_chunks", minimum=2)
    if n_chunks % 2:
        raise ValueError(f"n_chunks must be even, got {n_chunks}")
    b = tuple(V.integer(x, "bins", minimum=1) for x in bins)
    if len(b) != 3:
        raise ValueError(f"bins must hold 3 counts, got {bins!r}")
    v_max = V.positive(v_max, "v_max")
    rng = np.random.default_rng(seed)
    m = params.n_cars
    rides = TiltAWhirl(n_rides, params, Schedule.run_only(), t0=rng.uniform(0, 100, n_rides),
                       phi=rng.uniform(-np.pi, np.pi, (n_rides, m)),
                       dphi=rng.uniform(-1, 1, (n_rides, m)))
    rides.advance(int(round(transient / h)), h, threads=threads)
    n_samples = max(n_chunks, int(round(duration / (h * sample_every))))
    per_chunk = n_samples // n_chunks
    chunks = np.zeros((n_chunks,) + b)
    dist = StateDistribution(np.ones((1,) + b), v_max)   # for cell_index only
    ncell = b[0] * b[1] * b[2]
    offs = params.car_offsets[None, :]
    with bar(n_chunks * per_chunk, "distribution", progress) as pb:
        for c in range(n_chunks):
            acc = np.zeros(ncell)
            for _ in range(per_chunk):
                rides.advance(sample_every, h, threads=threads)
                x = 3.0 * (rides.theta()[:, None] + offs)
                ix, ip, iv = dist.cell_index(x, rides.phi, rides.dphi)
                acc += np.bincount(((ix * b[1] + ip) * b[2] + iv).ravel(), minlength=ncell)
                pb.update(1)
            chunks[c] = acc.reshape(b)
    meta = {"params": params.__dict__, "n_rides": n_rides, "duration": n_chunks * per_chunk
            * sample_every * h, "transient": transient, "h": h, "sample_every": sample_every,
            "seed": seed, "bins": list(b)}
    return StateDistribution(chunks, v_max, meta)


def load_or_build(path, **kwargs) -> StateDistribution:
    """Load the distribution stored at ``path``, or build it and store it there.

    A stored file whose building parameters differ from ``kwargs`` (where
    given) is rebuilt.
    """
    path = os.fspath(path)
    if os.path.exists(path):
        d = StateDistribution.load(path)
        want = {k: v for k, v in kwargs.items() if k in ("n_rides", "duration", "h", "seed")}
        if all(d.meta.get(k) == v or (k == "duration" and abs(d.meta.get(k, 0) - v) < 1.0)
               for k, v in want.items()):
            return d
    d = build_distribution(**kwargs)
    d.save(path)
    return d
