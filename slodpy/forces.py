"""Field forces acting on bodies (particles, or cluster centres of mass).

Every force is written per unit mass: it returns an *acceleration*, so a
cluster of identical particles feels exactly what each of its members would.
Forces split into two parts, which the integrators treat differently:

* an **affine** part ``a = c - k v`` (uniform gravity, linear drag, the
  steady part of wind), folded over all forces into one vector ``c`` (m/s^2)
  and one rate ``k`` (1/s) and handled inside fused compiled kernels; the
  ``"exact"`` integrator solves this part in closed form, so stiff linear
  drag is stable at any dt;
* a **general** part added into an acceleration array by :meth:`Force.accumulate`
  (turbulence, vortices, attractors, n-body gravity, quadratic drag...).
"""

from __future__ import annotations

import numpy as np

from slodpy import _validate as V

__all__ = ["Force", "Gravity", "Drag", "Wind", "Turbulence", "Vortex", "Attractor", "Buoyancy"]


class Force:
    """Base class of all forces.

    Subclasses override :meth:`affine` and/or :meth:`accumulate`, and set
    ``has_general = True`` when :meth:`accumulate` adds anything.
    """

    #: True when :meth:`accumulate` contributes (the engine skips it otherwise).
    has_general = False
    #: True when :meth:`accumulate` reads ``vel``. Velocity Verlet then evaluates
    #: the force again at a predicted end-of-step velocity and never caches it;
    #: forces of position and time only should set it False (they are cheaper).
    velocity_dependent = True
    #: True when :meth:`accumulate` and :meth:`jacobian` take a ``body_size``
    #: keyword (n,) in metres: the force treats bodies as extended (SLOD
    #: passes each cluster's half breadth; n-body gravity softens by it).
    sized_bodies = False
    #: True when :meth:`accumulate` at a body depends on that body alone (an
    #: external field). Under SLOD the default :meth:`carry` then keeps a
    #: regrouping's unchanged clusters' cached acceleration and evaluates only
    #: the new clusters; False (the default for a subclass) makes the engine
    #: evaluate afresh after every regrouping.
    external_field = False

    def carry(self, old, new, kept_old, kept_new, changed, t):
        """This force's part of a cached acceleration carried over a regrouping of the bodies.

        Velocity Verlet caches the closing acceleration of the
        velocity-independent general forces for the next step's opening kick.
        When SLOD's maintenance regroups some clusters between the two, the
        engine asks every such force for what changes: the bodies
        ``new.pos[kept_new]`` are ``old.pos[kept_old]`` (same position and
        mass), the rest of ``new`` (rows ``changed``) are new clusters.

        Parameters
        ----------
        old, new : slodpy.integrate.BodySet
            The bodies of the cached evaluation and of the next step: ``pos``
            (n, d) in m, ``vel`` (n, d) in m/s, ``mass`` (n,) in kg, ``size``
            (n,) in m or None (the ``body_size`` the force was or will be
            given).
        kept_old, kept_new : ndarray of int64, shape (k,)
            Rows of the same bodies in ``old`` and ``new``.
        changed : ndarray of int64, shape (c,)
            Rows of ``new`` that are not in ``old``.
        t : float
            Time of the cached evaluation (the next step's start), in s.

        Returns
        -------
        tuple or None
            ``(correction, at_changed)``: what to add to the kept bodies' cached
            acceleration, shape (k, d) in m/s^2 or None for nothing, and this
            force's acceleration of the changed bodies, shape (c, d); or None
            when it cannot be carried (the engine then evaluates every force
            afresh). The default carries an external field
            (:attr:`external_field`): nothing to add, and :meth:`accumulate`
            at the changed rows only.
        """
        if not self.external_field:
            return None
        d = new.pos.shape[1]
        out = np.zeros((changed.size, d))
        if changed.size:
            pos, vel, mass = new.pos[changed], new.vel[changed], new.mass[changed]
            if self.sized_bodies and new.size is not None:
                self.accumulate(pos, vel, mass, t, out, body_size=new.size[changed])
            else:
                self.accumulate(pos, vel, mass, t, out)
        return None, out

    def affine(self, d: int) -> tuple[np.ndarray, float]:
        """Return ``(c, k)``: this force's acceleration ``c - k v`` part.

        Parameters
        ----------
        d : int
            Spatial dimension of the bodies.

        Returns
        -------
        c : ndarray, shape (d,)
            Constant acceleration in m/s^2.
        k : float
            Linear drag rate in 1/s (>= 0).
        """
        return np.zeros(d), 0.0

    def accumulate(self, pos, vel, mass, t, out) -> None:
        """Add this force's general acceleration (m/s^2) to ``out``.

        Parameters
        ----------
        pos, vel : ndarray, shape (n, d)
            Body positions (m) and velocities (m/s).
        mass : ndarray, shape (n,)
            Body masses (kg).
        t : float
            Simulated time in seconds.
        out : ndarray, shape (n, d)
            Accumulator, modified in place.
        """

    def jacobian(self, pos, vel, mass, t):
        """Jacobians of the general acceleration at each body (SLOD's affine motion).

        The default differentiates :meth:`accumulate` by central differences,
        moving each body alone (steps of ``1e-6 (1 + |x|)``), which is right
        for an external field; a force whose field depends on the other
        bodies (mutual gravity) must override it. Subclasses with an analytic
        Jacobian override it too.

        Parameters
        ----------
        pos, vel : ndarray, shape (n, d)
            Body positions (m) and velocities (m/s).
        mass : ndarray, shape (n,)
            Body masses (kg).
        t : float
            Simulated time in seconds.

        Returns
        -------
        jx : ndarray, shape (n, d, d)
            ``jx[i, a, b] = d a_a / d x_b`` at body i, in 1/s^2.
        jv : ndarray, shape (n, d, d), or None
            ``d a_a / d v_b`` in 1/s; None when the general part does not
            depend on velocity.
        """
        pos = np.ascontiguousarray(pos, dtype=np.float64)
        vel = np.ascontiguousarray(vel, dtype=np.float64)
        n, d = pos.shape
        jx = np.zeros((n, d, d))
        if not self.has_general or n == 0:
            return jx, None
        jx = _central_differences(lambda p: self._general(p, vel, mass, t), pos)
        jv = None
        if self.velocity_dependent:
            jv = _central_differences(lambda v: self._general(pos, v, mass, t), vel)
        return jx, jv

    def _general(self, pos, vel, mass, t):
        out = np.zeros(pos.shape)
        self.accumulate(pos, vel, mass, t, out)
        return out

    def acceleration(self, pos, vel, mass=None, t=0.0) -> np.ndarray:
        """Return the total acceleration (m/s^2) this force gives each body, shape (n, d).

        A convenience for inspection and tests; the engine uses the fused path.
        """
        pos = V.as_points(pos, "pos")
        n, d = pos.shape
        vel = V.as_points(vel, "vel", d=d, n=n)
        mass = np.ones(n) if mass is None else V.as_masses(mass, "mass", n)
        t = V.real(t, "t")
        c, k = self.affine(d)
        out = np.empty((n, d))
        out[:] = c
        out -= k * vel
        if self.has_general:
            self.accumulate(pos, vel, mass, t, out)
        return out


def _central_differences(f, x):
    """``J[i, a, b] = d f_a / d x_b`` at every row of ``x`` (n, d), each row moved alone.

    Every row is moved by the same component at once, which is a per-row
    derivative because ``f`` acts on each row independently (an external field).
    """
    n, d = x.shape
    jac = np.empty((n, d, d))
    h = 1e-6 * (1.0 + np.abs(x))
    for b in range(d):  # d calls on all bodies, not a loop over bodies
        xp = x.copy()
        xm = x.copy()
        xp[:, b] += h[:, b]
        xm[:, b] -= h[:, b]
        jac[:, :, b] = (f(xp) - f(xm)) / (xp[:, b] - xm[:, b])[:, None]
    return jac


class Gravity(Force):
    """Uniform gravitational acceleration.

    Parameters
    ----------
    g : array_like, shape (d,), or float, default (0, 0, -9.81)
        The acceleration in m/s^2. A float means ``(0, ..., -g)`` along the
        last axis (up is the last axis everywhere in slodpy).
    """

    def __init__(self, g=(0.0, 0.0, -9.81)):
        if np.ndim(g) == 0:
            self._scalar = V.real(g, "g")
            self.g = None
        else:
            self._scalar = None
            self.g = V.as_vector(g, "g")

    def affine(self, d):
        if self.g is None:
            c = np.zeros(d)
            c[-1] = -self._scalar
            return c, 0.0
        if self.g.shape[0] != d:
            raise ValueError(f"Gravity g has {self.g.shape[0]} components but the bodies are {d}-D")
        return self.g.copy(), 0.0

    def __repr__(self):
        return f"Gravity(g={self.g.tolist() if self.g is not None else self._scalar})"


class Drag(Force):
    """Drag towards the velocity of still (or moving) air.

    Parameters
    ----------
    k : float
        Linear: rate in 1/s, ``a = -k (v - u)``. Quadratic: coefficient in
        1/m, ``a = -k |v - u| (v - u)``. Per unit mass, so a cluster of
        identical particles is slowed exactly as each of them would be.
    quadratic : bool, default False
        Quadratic (high Reynolds number) drag instead of linear.
    air_velocity : array_like, shape (d,), optional
        Velocity ``u`` of the medium in m/s (zero by default).
    """

    def __init__(self, k, *, quadratic: bool = False, air_velocity=None):
        self.k = V.positive(k, "k", allow_zero=True)
        self.quadratic = bool(quadratic)
        self.air_velocity = (None if air_velocity is None
                             else V.as_vector(air_velocity, "air_velocity"))
        self.has_general = self.quadratic

    def _u(self, d):
        if self.air_velocity is None:
            return np.zeros(d)
        if self.air_velocity.shape[0] != d:
            raise ValueError("Drag air_velocity dimension does not match the bodies")
        return self.air_velocity

    def affine(self, d):
        if self.quadratic:
            return np.zeros(d), 0.0
        return self.k * self._u(d), self.k

    def accumulate(self, pos, vel, mass, t, out):
        rel = vel - self._u(vel.shape[1])
        speed = np.sqrt(np.einsum("ij,ij->i", rel, rel))
        rel *= (-self.k * speed)[:, None]
        out += rel

    def jacobian(self, pos, vel, mass, t):
        """Quadratic drag: ``d a / d v = -k (|w| I + w w^T / |w|)``, ``w = v - u``; no
        position dependence. Linear drag is all affine (its ``-k I`` enters SLOD's
        affine motion exactly, through the folded rate)."""
        n, d = np.shape(pos)
        jx = np.zeros((n, d, d))
        if not self.quadratic:
            return jx, None
        w = vel - self._u(d)
        s = np.sqrt(np.einsum("ij,ij->i", w, w))
        with np.errstate(divide="ignore", invalid="ignore"):
            ww = np.where(s[:, None, None] > 0, w[:, :, None] * w[:, None, :]
                          / s[:, None, None], 0.0)
        jv = -self.k * (s[:, None, None] * np.eye(d) + ww)
        return jx, jv

    def __repr__(self):
        return f"Drag(k={self.k}, quadratic={self.quadratic})"


def _check_dim(name: str, vec: np.ndarray, d: int) -> None:
    if vec.shape[0] != d:
        raise ValueError(f"{name} has {vec.shape[0]} components but the bodies are {d}-D")


def _unit(x, name: str, d: int | None = None) -> np.ndarray:
    """``x`` as a unit vector; ValueError naming ``name`` if it is zero or not finite."""
    v = V.as_vector(x, name, d)
    norm = float(np.linalg.norm(v))
    if norm == 0.0:
        raise ValueError(f"{name} must be a non-zero vector")
    return v / norm


def _rows(a: np.ndarray) -> np.ndarray:
    """Row-wise squared norms of an (n, d) array."""
    return np.einsum("ij,ij->i", a, a)


class Wind(Force):
    """Wind: linear drag towards a steady wind velocity, plus smooth gusts.

    The body is dragged towards the air velocity ``w + g(t)``::

        a = k (w + g(t) - v)

    The steady part ``k w - k v`` is affine (so the ``"exact"`` integrator is
    stable for any ``k``); the gusts add ``k g(t)``, uniform in space, so a
    cluster is pushed exactly as each of its members.

    Parameters
    ----------
    velocity : array_like, shape (d,)
        Steady wind velocity ``w`` in m/s; its length sets the dimension.
    k : float, default 1.0
        Drag rate in 1/s (>= 0).
    gust_amplitude : float, default 0.0
        RMS magnitude of the gust velocity ``g(t)`` in m/s (>= 0); 0 for
        steady wind.
    gust_period : float, default 2.0
        Typical period of a gust in seconds (> 0): ``g`` is a sum of
        ``gust_modes`` sinusoids with angular frequencies drawn uniformly in
        ``[0.5, 1.5] * 2 pi / gust_period``, random directions and phases.
    gust_modes : int, default 4
        Number of sinusoids (>= 1).
    seed : int, default 0
        Seed of the gust pattern: the same seed gives the same gusts.
    """

    external_field = True  # a field of each body's own position and time

    velocity_dependent = False

    def __init__(self, velocity, k=1.0, *, gust_amplitude=0.0, gust_period=2.0, gust_modes=4,
                 seed=0):
        self.velocity = V.as_vector(velocity, "velocity")
        self.k = V.positive(k, "k", allow_zero=True)
        self.gust_amplitude = V.positive(gust_amplitude, "gust_amplitude", allow_zero=True)
        self.gust_period = V.positive(gust_period, "gust_period")
        self.gust_modes = V.integer(gust_modes, "gust_modes", minimum=1)
        self.seed = V.integer(seed, "seed", minimum=0)
        d = self.velocity.shape[0]
        rng = np.random.default_rng(self.seed)
        m = self.gust_modes
        amp = rng.standard_normal((m, d))
        # mean square of sum_q A_q sin(.) is sum_q |A_q|^2 / 2: scale it to gust_amplitude^2
        amp *= self.gust_amplitude / np.sqrt(0.5 * np.sum(amp * amp))
        self._gust_amp = amp
        self._gust_omega = 2.0 * np.pi / self.gust_period * rng.uniform(0.5, 1.5, m)
        self._gust_phase = rng.uniform(0.0, 2.0 * np.pi, m)
        self.has_general = self.gust_amplitude > 0 and self.k > 0

    def gust(self, t) -> np.ndarray:
        """The gust part ``g(t)`` of the wind velocity at time ``t`` (s), in m/s, shape (d,)."""
        t = V.real(t, "t")
        return np.sin(self._gust_omega * t + self._gust_phase) @ self._gust_amp

    def affine(self, d):
        _check_dim("Wind velocity", self.velocity, d)
        return self.k * self.velocity, self.k

    def accumulate(self, pos, vel, mass, t, out):
        _check_dim("Wind velocity", self.velocity, out.shape[1])
        # one column at a time: the same additions as ``out += g`` with g of shape (d,),
        # whose broadcast over an inner dimension of 2 or 3 was about 3x slower
        for j, g in enumerate((self.k * self.gust(t)).tolist()):
            out[:, j] += g

    def jacobian(self, pos, vel, mass, t):
        """The gusts are uniform in space and do not depend on velocity: zero."""
        n, d = np.shape(pos)
        return np.zeros((n, d, d)), None

    def __repr__(self):
        return (f"Wind(velocity={self.velocity.tolist()}, k={self.k}, "
                f"gust_amplitude={self.gust_amplitude}, gust_period={self.gust_period})")


class Turbulence(Force):
    """Divergence-free turbulence: the curl of a random multi-octave vector potential.

    The potential is a sum of random plane waves (``modes`` per octave)::

        psi(x, t) = sum_q A_q sin(k_q . x + omega_q t + phi_q)

    and the acceleration is its curl, computed analytically::

        a(x, t) = sum_q (k_q x A_q) cos(k_q . x + omega_q t + phi_q)

    so ``div a = 0`` exactly (each term is a transverse wave, ``k_q . (k_q x A_q) = 0``),
    whatever the rounding of the cosine. In 2-D ``psi`` is a scalar stream
    function and ``a = (d psi / dy, -d psi / dx)``. The field depends on
    position and time only, so it acts on cluster centres of mass unchanged.

    Parameters
    ----------
    amplitude : float
        RMS magnitude of the acceleration in m/s^2 (>= 0), averaged over space.
    scale : float
        Wavelength of the largest eddies (the first octave) in m (> 0).
    octaves : int, default 3
        Number of octaves (>= 1); octave ``o`` has wavelengths
        ``scale / lacunarity**o`` and amplitude weight ``gain**o``.
    seed : int, default 0
        Seed of the random modes: the same seed gives the same field.
    time_scale : float or None, default 1.0
        Correlation time of the first octave in s (> 0): mode frequencies are
        drawn in ``[0.5, 1.5] * 2 pi / time_scale`` and grow as
        ``lacunarity**(2 o / 3)`` with the octave (Kolmogorov eddy turnover).
        None freezes the field.
    modes : int, default 8
        Plane waves per octave (>= 1). Cost per body is ``octaves * modes``
        cosines.
    lacunarity : float, default 2.0
        Wavenumber ratio between octaves (> 1).
    gain : float, default 0.5
        Amplitude ratio between octaves (> 0).
    workers : int, optional
        Threads of the compiled kernel (all by default; inside a step of
        ``Simulation(workers=k)`` at most ``k``, see
        :func:`slodpy._validate.thread_cap`). The result does not depend on it.
    extended_bodies : bool, default True
        Under SLOD a cluster of half breadth R (``body_size``) feels the field's
        mean over a ball of radius R, each mode weighted by
        ``F(|k| R) = 3 (sin y - y cos y) / y^3``, ``y = |k| R`` (and its
        :meth:`jacobian` is the slope of the least-squares linear fit over the
        ball): eddies smaller than a cluster, which push its members every
        which way, do not push the cluster as a whole. Point bodies (particles,
        singletons) get the point value, bit for bit. False: clusters feel the
        field at their centre of mass, as in the paper.

    Notes
    -----
    Wave vectors have uniformly random directions and magnitudes drawn
    log-uniformly within a factor 1.25 of ``2 pi lacunarity**o / scale``. The
    cosine is evaluated by a polynomial accurate to about 1e-11 (absolute).
    """

    external_field = True  # a field of each body's own position and time

    has_general = True
    velocity_dependent = False

    def __init__(self, amplitude, scale, octaves=3, *, seed=0, time_scale=1.0, modes=8,
                 lacunarity=2.0, gain=0.5, workers=None, extended_bodies=True):
        self.amplitude = V.positive(amplitude, "amplitude", allow_zero=True)
        self.scale = V.positive(scale, "scale")
        self.octaves = V.integer(octaves, "octaves", minimum=1)
        self.seed = V.integer(seed, "seed", minimum=0)
        self.time_scale = None if time_scale is None else V.positive(time_scale, "time_scale")
        self.modes = V.integer(modes, "modes", minimum=1)
        self.lacunarity = V.real(lacunarity, "lacunarity")
        if self.lacunarity <= 1.0:
            raise ValueError(f"lacunarity must be > 1, got {self.lacunarity!r}")
        self.gain = V.positive(gain, "gain")
        V.threads(workers)  # refuse a bad count now; it is resolved per call
        self._nthreads = workers
        if not isinstance(extended_bodies, bool | np.bool_):
            raise TypeError(f"extended_bodies must be a bool, got {type(extended_bodies)}")
        self.extended_bodies = bool(extended_bodies)
        self.sized_bodies = self.extended_bodies
        self._tables = {}
        self._ball_cache = None  # (t, centres, radii, field) of the last jacobian call

    @property
    def finest_wavelength(self) -> float:
        """Nominal wavelength of the last octave, ``scale / lacunarity**(octaves - 1)``, in m.

        The smallest eddies' size (each mode's wavelength is within a factor
        1.25 of its octave's). Under SLOD with affine motion it is the scale
        to hold ``max_breadth`` below for an error near the resolution floor:
        on the smoke scene a breadth just under this wavelength keeps the
        density error within twice the floor's, and twice that breadth gives
        over five times the floor's (``docs/slod.md``, *Choosing the breadth*).
        """
        return self.scale / self.lacunarity ** (self.octaves - 1)

    def _threads(self, pos):
        # ~100 flops and 24 cosines per body: a second thread pays from a few
        # thousand bodies on an idle machine, later on a busy one
        return V.threads_for(len(pos), V.threads(self._nthreads), 8192)

    def _modes(self, d: int):
        """(wavevec (m, d), coef (m, d), potential amplitude (m, c), phase (m,), omega (m,))."""
        if d not in (2, 3):
            raise ValueError(f"Turbulence needs 2-D or 3-D bodies, got d = {d}")
        if d in self._tables:
            return self._tables[d]
        rng = np.random.default_rng([self.seed, d])
        m, n_oct = self.modes, self.octaves
        octave = np.repeat(np.arange(n_oct), m)
        mtot = octave.size
        direction = rng.standard_normal((mtot, d))
        direction /= np.linalg.norm(direction, axis=1)[:, None]
        kmag = 2.0 * np.pi / self.scale * self.lacunarity ** octave \
            * np.exp(rng.uniform(-np.log(1.25), np.log(1.25), mtot))
        wavevec = direction * kmag[:, None]
        weight = self.gain ** octave
        if d == 3:
            # curl coefficient k x A, perpendicular to k, of length weight
            b = np.cross(wavevec, rng.standard_normal((mtot, 3)))
            b *= (weight / np.linalg.norm(b, axis=1))[:, None]
        else:
            sign = rng.choice([-1.0, 1.0], mtot)
            b = np.stack([direction[:, 1], -direction[:, 0]], axis=1) * (sign * weight)[:, None]
        phase = rng.uniform(0.0, 2.0 * np.pi, mtot)
        if self.time_scale is None:
            omega = np.zeros(mtot)
        else:
            omega = 2.0 * np.pi / self.time_scale * rng.uniform(0.5, 1.5, mtot) \
                * rng.choice([-1.0, 1.0], mtot) * self.lacunarity ** (2.0 * octave / 3.0)
        # mean square of sum_q B_q cos(.) over space is sum_q |B_q|^2 / 2
        b *= self.amplitude / np.sqrt(0.5 * np.sum(b * b))
        if d == 3:
            # A = (B x k) / |k|^2 so that k x A = B (B is perpendicular to k)
            pot = np.cross(b, wavevec) / (kmag * kmag)[:, None]
        else:
            # a = sum psi_q (k_y, -k_x) cos(.): psi_q = B_q . (k_y, -k_x) / |k|^2
            pot = (b[:, 0] * wavevec[:, 1] - b[:, 1] * wavevec[:, 0]) / (kmag * kmag)
            pot = pot[:, None]
        table = (
            np.ascontiguousarray(wavevec.T), np.ascontiguousarray(b.T), wavevec, pot,
            phase, omega,
        )
        self._tables[d] = table
        return table

    def _phase(self, table, t):
        return table[4] + table[5] * t

    def _split_sizes(self, pos, body_size):
        """Rows of point bodies and of extended ones (radius > 0), or None if all points."""
        if body_size is None or not self.extended_bodies:
            return None
        size = np.asarray(body_size, dtype=np.float64)
        if size.shape != (pos.shape[0],):
            raise ValueError(f"body_size must have shape ({pos.shape[0]},), got {size.shape}")
        ext = size > 0
        if not ext.any():
            return None
        return np.flatnonzero(~ext), np.flatnonzero(ext), size

    def accumulate(self, pos, vel, mass, t, out, body_size=None):
        from slodpy._core import _fields

        wavevec_t, coef_t, _, _, _, _ = table = self._modes(pos.shape[1])
        pos = np.ascontiguousarray(pos, dtype=np.float64)
        theta = self._phase(table, t)
        split = self._split_sizes(pos, body_size)
        if split is not None:
            # points get the point value (the same kernel, bit for bit), extended
            # bodies the field's mean over their ball
            point, ext, size = split
            pe, se = np.ascontiguousarray(pos[ext]), np.ascontiguousarray(size[ext])
            acc = self._cached_ball(pe, se, t)
            if acc is None:
                acc = np.zeros((ext.size, pos.shape[1]))
                _fields.add_cos_modes_ball(pe, se, self._kmag(wavevec_t), wavevec_t, coef_t,
                                           theta, acc, self._threads(pos))
            out[ext] += acc
            if point.size:
                acc = np.zeros((point.size, pos.shape[1]))
                pp = np.ascontiguousarray(pos[point])
                _fields.add_cos_modes(pp, wavevec_t, coef_t, theta, acc, self._threads(pp))
                out[point] += acc
            return
        if out.flags.c_contiguous and out.dtype == np.float64:
            _fields.add_cos_modes(pos, wavevec_t, coef_t, theta, out, self._threads(pos))
        else:
            tmp = np.zeros(pos.shape)
            _fields.add_cos_modes(pos, wavevec_t, coef_t, theta, tmp, self._threads(pos))
            out += tmp

    def jacobian(self, pos, vel, mass, t, body_size=None):
        """Analytic: ``d a / d x = -sum_q B_q k_q^T sin(k_q . x + omega_q t + phi_q)``
        (1/s^2, (n, d, d), traceless since the field is divergence-free); none in
        velocity. For an extended body of radius R (``body_size``, with
        ``extended_bodies``) each mode's term is weighted by
        ``G(|k_q| R) = (45 (sin y - y cos y) - 15 y^2 sin y) / y^5``: the slope of
        the field's least-squares linear fit over the ball."""
        from slodpy._core import _fields

        wavevec_t, coef_t, _, _, _, _ = table = self._modes(pos.shape[1])
        pos = np.ascontiguousarray(pos, dtype=np.float64)
        d = pos.shape[1]
        jx = np.zeros((pos.shape[0], d, d))
        theta = self._phase(table, t)
        split = self._split_sizes(pos, body_size)
        if split is None:
            _fields.add_cos_modes_jacobian(pos, wavevec_t, coef_t, theta, jx,
                                           self._threads(pos))
            return jx, None
        radius = np.ascontiguousarray(np.where(split[2] > 0, split[2], 0.0))
        # the field over the same balls comes in the same pass, at little extra cost:
        # kept for the engine step that follows at these centres and this time
        acc = np.zeros((pos.shape[0], d))
        _fields.add_cos_modes_ball_both(pos, radius, self._kmag(wavevec_t), wavevec_t,
                                        coef_t, theta, acc, jx, self._threads(pos))
        self._ball_cache = (float(t), pos.copy(), radius, acc)
        return jx, None

    @staticmethod
    def _kmag(wavevec_t):
        return np.sqrt((wavevec_t ** 2).sum(axis=0))

    def _cached_ball(self, pos, size, t):
        """The ball-filtered field the last :meth:`jacobian` computed alongside, if it was
        asked at exactly these centres, radii and time (else None). The kernels give the
        same bits either way (``add_cos_modes_ball_both``), so a hit changes only the cost."""
        cache = self._ball_cache
        if cache is None or cache[0] != t or cache[1].shape != pos.shape:
            return None
        if not (np.array_equal(cache[1], pos) and np.array_equal(cache[2], size)):
            return None
        return cache[3]

    def potential(self, pos, t=0.0) -> np.ndarray:
        """The vector potential ``psi`` whose curl is the acceleration.

        Parameters
        ----------
        pos : array_like, shape (n, d)
            Positions in m.
        t : float
            Time in s.

        Returns
        -------
        ndarray, shape (n, 3) in 3-D (m^2/s^2), shape (n,) in 2-D (stream function).
        """
        from slodpy._core import _fields

        pos = V.as_points(pos, "pos")
        t = V.real(t, "t")
        table = self._modes(pos.shape[1])
        pot = table[3]
        out = np.empty((pos.shape[0], pot.shape[1]))
        _fields.sum_sin_modes(pos, table[2], pot, self._phase(table, t), out, self._threads(pos))
        return out if pos.shape[1] == 3 else out[:, 0]

    def __repr__(self):
        return (f"Turbulence(amplitude={self.amplitude}, scale={self.scale}, "
                f"octaves={self.octaves}, seed={self.seed})")


class Vortex(Force):
    """A swirl around an axis with a Lamb-Oseen profile, finite on the axis.

    The acceleration is azimuthal (perpendicular to the axis and to the
    radius), of magnitude::

        a(r) = strength * (core_radius / r) * (1 - exp(-r^2 / core_radius^2))

    which grows linearly near the axis (``strength * r / core_radius``,
    solid-body like), peaks at ``0.638 strength`` at ``r = 1.12 core_radius``
    and decays as ``strength * core_radius / r`` outside. Positive strength
    turns counter-clockwise seen from the tip of ``axis``. The field is
    divergence-free.

    Parameters
    ----------
    center : array_like, shape (d,)
        A point on the axis, in m; its length sets the dimension.
    strength : float
        Acceleration scale in m/s^2 (any sign).
    core_radius : float, default 1.0
        Core radius in m (> 0).
    axis : array_like, shape (3,), optional
        Direction of the axis in 3-D (normalised; up, the last axis, by
        default). Must be None in 2-D, where the swirl is in the plane.
    """

    external_field = True  # a field of each body's own position and time

    has_general = True
    velocity_dependent = False

    def __init__(self, center, strength, core_radius=1.0, axis=None):
        self.center = V.as_vector(center, "center")
        self.strength = V.real(strength, "strength")
        self.core_radius = V.positive(core_radius, "core_radius")
        d = self.center.shape[0]
        if d == 2:
            if axis is not None:
                raise ValueError("axis must be None for a 2-D vortex (it swirls in the plane)")
            self.axis = None
        else:
            self.axis = np.array([0.0, 0.0, 1.0]) if axis is None else _unit(axis, "axis", 3)

    def accumulate(self, pos, vel, mass, t, out):
        _check_dim("Vortex center", self.center, pos.shape[1])
        rel = pos - self.center
        if self.axis is None:
            swirl = np.empty_like(rel)
            swirl[:, 0] = -rel[:, 1]
            swirl[:, 1] = rel[:, 0]
        else:
            ax, ay, az = self.axis
            rel -= (rel @ self.axis)[:, None] * self.axis
            x, y, z = rel[:, 0], rel[:, 1], rel[:, 2]
            swirl = np.empty_like(rel)       # axis x rel, by columns (np.cross is slow)
            swirl[:, 0] = ay * z - az * y
            swirl[:, 1] = az * x - ax * z
            swirl[:, 2] = ax * y - ay * x
        rc2 = self.core_radius * self.core_radius
        r2 = _rows(rel)
        # (1 - exp(-r^2/rc^2)) / r^2 -> 1/rc^2 on the axis
        with np.errstate(divide="ignore", invalid="ignore"):
            profile = np.where(r2 > 1e-12 * rc2, -np.expm1(-r2 / rc2) / r2, 1.0 / rc2)
        swirl *= (self.strength * self.core_radius * profile)[:, None]
        out += swirl

    def jacobian(self, pos, vel, mass, t):
        """Analytic. With ``a = s r_c P(q) A x``, ``x`` the offset from the centre, ``A``
        the cross product with the axis (the quarter turn in 2-D), ``q`` the squared
        distance from the axis and ``P(q) = (1 - exp(-q / r_c^2)) / q``:
        ``d a / d x = s r_c (P A + 2 P'(q) (A x)(Pi x)^T)``, ``Pi`` the projection
        off the axis. None in velocity."""
        _check_dim("Vortex center", self.center, pos.shape[1])
        d = pos.shape[1]
        rel = pos - self.center
        if self.axis is None:
            A = np.array([[0.0, -1.0], [1.0, 0.0]])
            perp = rel
        else:
            ax, ay, az = self.axis
            A = np.array([[0.0, -az, ay], [az, 0.0, -ax], [-ay, ax, 0.0]])
            perp = rel - (rel @ self.axis)[:, None] * self.axis
        rc2 = self.core_radius * self.core_radius
        q = _rows(perp)
        small = q < 1e-6 * rc2
        qs = np.where(small, 1.0, q)
        e = np.exp(-q / rc2)
        P = np.where(small, (1.0 - 0.5 * q / rc2) / rc2, -np.expm1(-q / rc2) / qs)
        dP = np.where(small, -0.5 / (rc2 * rc2) + q / (3.0 * rc2 ** 3), (e / rc2 - P) / qs)
        swirl = rel @ A.T
        jx = P[:, None, None] * A + 2.0 * dP[:, None, None] * swirl[:, :, None] \
            * perp[:, None, :]
        jx *= self.strength * self.core_radius
        return jx.reshape(pos.shape[0], d, d), None

    def __repr__(self):
        return (f"Vortex(center={self.center.tolist()}, strength={self.strength}, "
                f"core_radius={self.core_radius})")


class Attractor(Force):
    """A point attractor (or repeller, with negative strength).

    Parameters
    ----------
    center : array_like, shape (d,)
        Position in m; its length sets the dimension.
    strength : float
        ``"inverse-square"``: ``G M`` in m^3/s^2, ``a = -strength r / (|r|^2 + softening^2)^(3/2)``.
        ``"linear"``: spring rate in 1/s^2, ``a = -strength r`` (a harmonic
        well of angular frequency ``sqrt(strength)``). Negative repels.
    softening : float, default 0.0
        Plummer softening length in m (>= 0), inverse-square only. A body
        exactly at the centre feels no force.
    falloff : {"inverse-square", "linear"}
    """

    external_field = True  # a field of each body's own position and time

    has_general = True
    velocity_dependent = False
    FALLOFFS = ("inverse-square", "linear")

    def __init__(self, center, strength, softening=0.0, falloff="inverse-square"):
        self.center = V.as_vector(center, "center")
        self.strength = V.real(strength, "strength")
        self.softening = V.positive(softening, "softening", allow_zero=True)
        if falloff not in self.FALLOFFS:
            raise ValueError(f"falloff must be one of {self.FALLOFFS}, got {falloff!r}")
        self.falloff = falloff

    def accumulate(self, pos, vel, mass, t, out):
        _check_dim("Attractor center", self.center, pos.shape[1])
        rel = pos - self.center
        if self.falloff == "linear":
            rel *= -self.strength
        else:
            s2 = _rows(rel) + self.softening * self.softening
            with np.errstate(divide="ignore", invalid="ignore"):
                f = np.where(s2 > 0, -self.strength / (s2 * np.sqrt(s2)), 0.0)
            rel *= f[:, None]
        out += rel

    def jacobian(self, pos, vel, mass, t):
        """Analytic: ``-strength I`` (linear), or
        ``-strength (I / s^3 - 3 x x^T / s^5)``, ``s^2 = |x|^2 + softening^2``
        (inverse-square; zero where s = 0). None in velocity."""
        _check_dim("Attractor center", self.center, pos.shape[1])
        n, d = pos.shape
        if self.falloff == "linear":
            return np.broadcast_to(-self.strength * np.eye(d), (n, d, d)).copy(), None
        rel = pos - self.center
        s2 = _rows(rel) + self.softening * self.softening
        with np.errstate(divide="ignore", invalid="ignore"):
            inv3 = np.where(s2 > 0, 1.0 / (s2 * np.sqrt(s2)), 0.0)
            inv5 = np.where(s2 > 0, inv3 / s2, 0.0)
        jx = inv3[:, None, None] * np.eye(d) - 3.0 * inv5[:, None, None] * rel[:, :, None] \
            * rel[:, None, :]
        return -self.strength * jx, None

    def potential(self, pos) -> np.ndarray:
        """Potential energy per unit mass (J/kg) at ``pos`` (n, d), shape (n,).

        ``-strength / sqrt(|r|^2 + softening^2)`` or ``strength |r|^2 / 2``.
        """
        pos = V.as_points(pos, "pos", d=self.center.shape[0])
        r2 = _rows(pos - self.center)
        if self.falloff == "linear":
            return 0.5 * self.strength * r2
        s = np.sqrt(r2 + self.softening * self.softening)
        with np.errstate(divide="ignore"):
            return -self.strength / s

    def __repr__(self):
        return (f"Attractor(center={self.center.tolist()}, strength={self.strength}, "
                f"softening={self.softening}, falloff={self.falloff!r})")


class Buoyancy(Force):
    """Upward acceleration of hot gas, weakening with height as it cools.

    Along the last axis (up), independent of mass and velocity::

        a_up(z) = strength * exp(-max(z - base, 0) / scale_height)

    Parameters
    ----------
    strength : float
        Acceleration at and below ``base`` in m/s^2 (negative sinks).
    scale_height : float or None, default None
        e-folding height in m (> 0); None for a uniform (affine) push.
    base : float, default 0.0
        Height in m where the decay starts.
    """

    external_field = True  # a field of each body's own position and time

    velocity_dependent = False

    def __init__(self, strength, scale_height=None, base=0.0):
        self.strength = V.real(strength, "strength")
        self.scale_height = None if scale_height is None else V.positive(scale_height,
                                                                         "scale_height")
        self.base = V.real(base, "base")
        self.has_general = self.scale_height is not None

    def affine(self, d):
        c = np.zeros(d)
        if self.scale_height is None:
            c[-1] = self.strength
        return c, 0.0

    def accumulate(self, pos, vel, mass, t, out):
        # strength * exp(-max(z - base, 0) / H), the same operations in the same order,
        # in place in one temporary (each fresh (n,) temporary cost a pass of page faults)
        a = pos[:, -1] - self.base
        np.maximum(a, 0.0, out=a)
        np.negative(a, out=a)
        np.divide(a, self.scale_height, out=a)
        np.exp(a, out=a)
        np.multiply(self.strength, a, out=a)
        out[:, -1] += a

    def jacobian(self, pos, vel, mass, t):
        """Analytic: only ``d a_up / d z = -strength / H exp(-(z - base) / H)`` above
        ``base`` (0 below, and everywhere for a uniform push). None in velocity."""
        n, d = np.shape(pos)
        jx = np.zeros((n, d, d))
        if self.scale_height is not None:
            h = pos[:, -1] - self.base
            jx[:, -1, -1] = np.where(h > 0, -self.strength / self.scale_height
                                     * np.exp(-np.maximum(h, 0.0) / self.scale_height), 0.0)
        return jx, None

    def __repr__(self):
        return (f"Buoyancy(strength={self.strength}, scale_height={self.scale_height}, "
                f"base={self.base})")
