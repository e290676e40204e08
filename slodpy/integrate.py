"""Integrators and the dynamics engine that steps bodies.

The engine knows nothing of clusters: it steps whatever bodies it is given
(particles at full detail, cluster centres of mass under SLOD).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from slodpy import _validate as V
from slodpy._core import _kernels

__all__ = ["Engine", "INTEGRATORS", "BodySet"]


class BodySet(NamedTuple):
    """A set of bodies as the engine steps them (see :meth:`Engine.carry_cache`).

    Attributes
    ----------
    pos, vel : ndarray, shape (n, d)
        Positions (m) and velocities (m/s).
    mass : ndarray, shape (n,)
        Masses (kg).
    size : ndarray, shape (n,), or None
        Each body's size (m), the ``body_size`` of :meth:`Engine.step`.
    """

    pos: np.ndarray
    vel: np.ndarray
    mass: np.ndarray
    size: np.ndarray | None

#: Integrator names accepted by :class:`Engine` and :class:`slodpy.Simulation`.
INTEGRATORS = ("euler", "verlet", "exact")


def fold_affine(forces, d: int) -> tuple[np.ndarray, float]:
    """Sum the affine parts ``c - k v`` of ``forces`` into one ``(c, k)``."""
    c = np.zeros(d)
    k = 0.0
    for f in forces:
        fc, fk = f.affine(d)
        c += fc
        k += fk
    return c, k


class Engine:
    """Forces + integrator + colliders: advances bodies by one step.

    Parameters
    ----------
    forces : sequence of Force
        Field (and n-body) forces, see :mod:`slodpy.forces`.
    colliders : sequence of Collider
        Applied after integration, in order; see :mod:`slodpy.colliders`.
    integrator : {"verlet", "euler", "exact"}
        ``"verlet"``: velocity Verlet (kick-drift-kick), second order (also
        with drag), exact for constant acceleration. ``"euler"``: symplectic Euler, first order.
        ``"exact"``: exact integration of the affine part ``c - k v`` with the
        other forces held constant over the step; stable at any dt for any
        linear drag.
    workers : int, optional
        Threads for the compiled kernels (all available by default): a cap on
        every kernel the step runs, the forces' and colliders' too
        (:func:`slodpy._validate.thread_cap`).
    """

    def __init__(self, forces=(), colliders=(), integrator="verlet", workers=None):
        if integrator not in INTEGRATORS:
            raise ValueError(f"integrator must be one of {INTEGRATORS}, got {integrator!r}")
        self.forces = list(forces)
        self.colliders = list(colliders)
        self.integrator = integrator
        self.nthreads = V.threads(workers)
        self._cached = None  # (key, general acceleration at the end of the last step)
        #: how many times :meth:`carry_cache` carried the cache over a regrouping
        self.carries = 0
        #: how many times :meth:`prime_cache` evaluated a next step's opening force ahead
        self.primes = 0

    primes = 0  # class default: an engine restored from an older checkpoint

    def _cached_forces(self):
        """The forces whose closing acceleration velocity Verlet caches (general and
        velocity-independent), and the cache's signature of them (their identities)."""
        fixed = [f for f in self.forces if f.has_general and not f.velocity_dependent]
        return fixed, tuple(id(f) for f in fixed)

    def carries_cache(self, key) -> bool:
        """Whether the cache holds the closing acceleration of body set ``key``, of
        forces that may carry it (the cheap test before :meth:`carry_cache`)."""
        cached = self._cached
        if cached is None or cached[0] != key:
            return False
        fixed, signature = self._cached_forces()
        return bool(fixed) and cached[1] == signature and all(_may_carry(f) for f in fixed)

    def carry_cache(self, key, new_key, old, new, kept_old, kept_new, t) -> bool:
        """Carry the cached closing acceleration of body set ``key`` over to ``new_key``.

        Under SLOD, maintenance regroups a few clusters between one step's
        closing force evaluation and the next step's opening kick; without
        this the next step evaluates every body's force again. Here the
        bodies that did not change keep their cached acceleration plus what
        each force says the regrouping changed there (nothing for an external
        field; for n-body gravity the field of the new clusters less that of
        the ones they replaced), and only the new bodies are evaluated
        (:meth:`slodpy.forces.Force.carry`).

        Parameters
        ----------
        key, new_key : hashable
            The ``cache_key`` of the cached step and of the next one.
        old, new : BodySet
            The bodies of the cached evaluation and of the next step.
        kept_old, kept_new : ndarray of int64, shape (k,)
            Rows of the same bodies (same position and mass) in ``old`` and ``new``.
        t : float
            Time of the cached evaluation (the next step's start), in s.

        Returns
        -------
        bool
            True when the cache now holds ``new_key``'s acceleration; False
            when it was left alone (no cache of ``key``, most bodies new, or a
            force that cannot carry it): the next step then evaluates afresh.
        """
        if not self.carries_cache(key):
            return False
        n, d = new.pos.shape
        keep = np.zeros(n, dtype=bool)
        keep[kept_new] = True
        changed = np.flatnonzero(~keep)
        if 2 * changed.size > n:
            return False  # most bodies new: a fresh evaluation costs no more
        acc = np.empty((n, d))
        acc[kept_new] = self._cached[2][kept_old]
        at_changed = np.zeros((changed.size, d))
        fixed, _ = self._cached_forces()
        with V.thread_cap(self.nthreads):
            for f in fixed:
                part = f.carry(old, new, kept_old, kept_new, changed, t)
                if part is None:
                    return False
                correction, value = part
                if correction is not None:
                    acc[kept_new] += correction
                at_changed += value
        acc[changed] = at_changed
        self._cached = (new_key, self._cached[1], acc)
        self.carries += 1
        return True

    def prime_cache(self, key, bodies, t) -> bool:
        """Evaluate the next step's opening acceleration now and cache it as ``key``'s.

        The same evaluation, of the same bodies at the same time, that the
        opening kick of a step with ``cache_key=key`` would make when it finds
        no cache (so the same bits): done ahead, at the end of the step that
        regrouped the bodies, when :meth:`carry_cache` declined. The work is
        the same; it falls in the step that caused it instead of doubling the
        next one's force evaluations (under SLOD a declined carry otherwise
        makes one frame short and the next long).

        Parameters
        ----------
        key : hashable
            The ``cache_key`` the next step will pass.
        bodies : BodySet
            The bodies as the next step will pass them (positions in m,
            velocities in m/s, masses in kg, sizes in m or None).
        t : float
            Time of the next step's start, in s.

        Returns
        -------
        bool
            True when the cache now holds ``key``'s acceleration; False when
            no cached force is general and velocity-independent (nothing to
            cache: the opening kick evaluates nothing either).
        """
        fixed, signature = self._cached_forces()
        if not fixed or self.integrator != "verlet":
            return False
        with V.thread_cap(self.nthreads):
            acc = _sum_general(fixed, bodies.pos, bodies.vel, bodies.mass, t, bodies.size)
        self._cached = (key, signature, acc)
        self.primes += 1
        return True

    def general_acceleration(self, pos, vel, mass, t):
        """The summed general (non-affine) acceleration, shape (n, d), or None."""
        return _sum_general([f for f in self.forces if f.has_general], pos, vel, mass, t)

    def jacobian(self, pos, vel, mass, t, body_size=None):
        """Jacobians of the total acceleration at each body, for SLOD's affine motion.

        Parameters
        ----------
        pos, vel : ndarray, shape (n, d)
            Positions (m) and velocities (m/s) of the bodies.
        mass : ndarray, shape (n,)
            Masses in kg.
        t : float
            Simulated time in seconds.
        body_size : ndarray, shape (n,), optional
            Size of each body in metres (under SLOD a cluster's half breadth),
            passed to forces that model extended bodies (``sized_bodies``).

        Returns
        -------
        jx : ndarray, shape (n, d, d)
            ``d a / d x`` of the general forces, 1/s^2.
        jv : ndarray, shape (n, d, d) or None
            ``d a / d v`` of the general forces, 1/s (None if none depends on v).
        k : float
            The folded linear drag rate (1/s): the affine part contributes
            ``-k I`` to ``d a / d v``, kept apart so it can be integrated exactly.
        """
        with V.thread_cap(self.nthreads):
            return self._jacobian(pos, vel, mass, t, body_size)

    def _jacobian(self, pos, vel, mass, t, body_size):
        n, d = pos.shape
        _, k = fold_affine(self.forces, d)
        jx = np.zeros((n, d, d))
        jv = None
        for f in self.forces:
            if not f.has_general:
                continue
            if body_size is not None and getattr(f, "sized_bodies", False):
                fx, fv = f.jacobian(pos, vel, mass, t, body_size=body_size)
            else:
                fx, fv = f.jacobian(pos, vel, mass, t)
            jx += fx
            if fv is not None and np.ndim(fv) == 3:  # None or 0.0: no velocity dependence
                jv = fv.copy() if jv is None else jv + fv
        return jx, jv, k

    def step(self, pos, vel, mass, t, dt, cache_key=None, body_size=None):
        """Advance bodies in place by ``dt`` seconds, then apply the colliders.

        Parameters
        ----------
        pos, vel : ndarray, shape (n, d), C-contiguous float64
            Positions (m) and velocities (m/s), modified in place.
        mass : ndarray, shape (n,)
            Masses in kg.
        t : float
            Simulated time at the start of the step, in seconds.
        dt : float
            Step in seconds, > 0.
        cache_key : hashable, optional
            Identifies the body set. When the previous step ended with the same
            key (same bodies, same forces, no collider hit), velocity Verlet
            reuses that step's closing acceleration of the velocity-independent
            forces instead of evaluating them again.
        body_size : ndarray, shape (n,), optional
            Size of each body in metres, for forces that model extended
            bodies (``Force.sized_bodies``; under SLOD a cluster's half breadth,
            so that n-body gravity softens a cluster by its extent).

        Returns
        -------
        hit : ndarray of bool, shape (n,)
            Bodies that a collider corrected this step.

        Notes
        -----
        Velocity Verlet closes each step with a kick that is implicit in the
        linear drag ``k`` (trapezoidal rule), and evaluates velocity-dependent
        general forces (``Force.velocity_dependent``, e.g. quadratic drag) at a
        predicted end-of-step velocity, so it stays second order with drag.
        """
        with V.thread_cap(self.nthreads):  # forces and colliders use at most these threads
            return self._step(pos, vel, mass, t, dt, cache_key, body_size)

    def _step(self, pos, vel, mass, t, dt, cache_key, body_size):
        dt = V.positive(dt, "dt")
        t = V.real(t, "t")
        n, d = pos.shape
        hit = np.zeros(n, dtype=bool)
        if n == 0:
            return hit
        c, k = fold_affine(self.forces, d)
        nt = V.threads_for(n, self.nthreads)
        fixed, signature = self._cached_forces()
        moving = [f for f in self.forces if f.has_general and f.velocity_dependent]
        cached, self._cached = self._cached, None
        if cached is not None and cache_key is not None and cached[0] == cache_key \
                and cached[1] == signature and cached[2].shape == pos.shape:
            fixed_acc = cached[2]
        else:
            fixed_acc = _sum_general(fixed, pos, vel, mass, t, body_size)
        extra = _add(fixed_acc, _sum_general(moving, pos, vel, mass, t, body_size))
        has = extra is not None
        ex = extra if has else _EMPTY[d]
        if self.integrator == "euler":
            _kernels.step_euler(pos, vel, c, k, ex, has, dt, nt)
        elif self.integrator == "exact":
            _kernels.step_exact(pos, vel, c, k, ex, has, dt, nt)
        elif not has:
            _kernels.step_verlet_affine(pos, vel, c, k, dt, nt)
        else:
            h = 0.5 * dt
            _kernels.kick_drift(pos, vel, c, k, ex, True, h, dt, nt)
            fixed_acc = _sum_general(fixed, pos, vel, mass, t + dt, body_size)
            if moving:
                # predict v(t + dt) with the half-step velocity, then kick with forces there
                v_half = vel.copy()
                pred = _add(fixed_acc, _sum_general(moving, pos, v_half, mass, t + dt, body_size))
                _kernels.kick(vel, c, k, pred, True, h, nt)
                closing = _add(fixed_acc, _sum_general(moving, pos, vel, mass, t + dt, body_size))
                vel[:] = v_half
            else:
                closing = fixed_acc
            _kernels.kick(vel, c, k, closing, True, h, nt)
            if fixed_acc is not None:
                self._cached = (cache_key, signature, fixed_acc)
        for col in self.colliders:
            hit |= col.collide(pos, vel)
        if self._cached is not None and hit.any():
            self._cached = None
        return hit


def _may_carry(force) -> bool:
    """Whether ``force`` may carry its cached acceleration (:meth:`Force.carry`): an
    external field with the default method, or a force with a method of its own."""
    from slodpy.forces import Force

    return bool(getattr(force, "external_field", False)) or \
        getattr(type(force), "carry", Force.carry) is not Force.carry


def _sum_general(forces, pos, vel, mass, t, body_size=None):
    """Sum of ``accumulate`` over ``forces`` into a new (n, d) array, or None if none."""
    if not forces:
        return None
    out = np.zeros_like(pos)
    for f in forces:
        if body_size is not None and getattr(f, "sized_bodies", False):
            f.accumulate(pos, vel, mass, t, out, body_size=body_size)
        else:
            f.accumulate(pos, vel, mass, t, out)
    return out


def _add(a, b):
    if a is None:
        return b
    if b is None:
        return a
    return a + b


_EMPTY = {2: np.zeros((1, 2)), 3: np.zeros((1, 3))}
