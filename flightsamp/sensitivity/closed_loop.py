"""Closed-loop rollouts with exact sensitivity Π, Π_ξ, Θ and uncertainty tubes (thesis §3.1).

:class:`ClosedLoop` binds a model (plant + controller), the uncertain parameters (p, p_n, δp), the
controller gains and an integration scheme. Its :meth:`~ClosedLoop.tubes` runs the nominal closed loop
along a desired trajectory and returns the nominal states and inputs, the tube radii r_q, r_u
(eq. 3.8) and the final conditions S_F that the next segment starts from (§4.1); :meth:`~ClosedLoop.tubes_batch`
does the same for B trajectories at once; :meth:`~ClosedLoop.simulate` runs the closed loop with *true*
parameters p ≠ p_n (the controller still uses p_n), for finite differences and Monte Carlo.

Time grid: a desired trajectory of N samples at t_k = t0 + k dt covers N steps; the outputs are given at
the N sample times (state q_k, input u_k = μ(q_k, q_d,k)), and the final conditions at t0 + N dt, which is
where a concatenated next segment starts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from flightsamp.dynamics.params import UncertainParameters
from flightsamp.layout import Layout
from flightsamp.sensitivity import kernels as _kernels
from flightsamp.sensitivity.integrators import DEFAULT_INTEGRATOR, INTEGRATORS  # noqa: F401 (re-exported)
from flightsamp.trajectory import DesiredTrajectory


@dataclass(frozen=True)
class SensitivityConditions:
    """Closed-loop conditions at one instant: the S₀ / S_F of a tree node (§4.1).

    Attributes
    ----------
    state : ndarray (n_q,)      plant state q.
    controller_state : ndarray (n_ξ,)  controller state ξ (empty for Lee).
    Pi : ndarray (n_q, n_p)     Π = ∂q/∂p.
    Pi_xi : ndarray (n_ξ, n_p)  Π_ξ = ∂ξ/∂p.
    t_s : float                 time, s.
    """

    state: np.ndarray
    controller_state: np.ndarray
    Pi: np.ndarray
    Pi_xi: np.ndarray
    t_s: float = 0.0

    def stacked(self) -> tuple[np.ndarray, np.ndarray]:
        """(s, S) with s = [q, ξ] and S = [Π; Π_ξ]."""
        return np.concatenate([self.state, self.controller_state]), np.vstack([self.Pi, self.Pi_xi])


@dataclass(slots=True)
class TubeResult:
    """Nominal closed loop and tubes along one desired trajectory.

    Attributes
    ----------
    t0_s, dt_s : float      first sample time and period, s (``time_s`` gives the (N,) sample times).
    q_n : (N, n_q)          nominal plant states (layout ``state_layout``).
    xi_n : (N, n_ξ)         nominal controller states.
    u_n : (N, n_u)          nominal inputs, unclipped (layout ``input_layout``).
    r_q : (N, n_q)          state tube radii, units of the state: over the ellipsoid r_q,i = √(n_iᵀ Π W Πᵀ n_i)
                            (eq. 3.8), over the box r_q,i = Σ_j |Π_ij| δp_j (``uncertainty.set``).
    r_xi : (N, n_ξ)         controller-state tube radii.
    r_u : (N, n_u)          input tube radii (the same with Θ).
    final : SensitivityConditions  S_F at t0 + N dt.
    Pi, Pi_xi, Theta : (N, ·, n_p) or None   sensitivities, when requested.
    uncertainty : UncertainParameters
    state_layout, input_layout : Layout
    """

    t0_s: float
    dt_s: float
    q_n: np.ndarray
    xi_n: np.ndarray
    u_n: np.ndarray
    r_q: np.ndarray
    r_xi: np.ndarray
    r_u: np.ndarray
    final: SensitivityConditions
    uncertainty: UncertainParameters
    state_layout: Layout
    input_layout: Layout
    Pi: np.ndarray | None = None
    Pi_xi: np.ndarray | None = None
    Theta: np.ndarray | None = None

    @property
    def r_pos(self) -> np.ndarray:
        """Position tube radii (N, 3 or 2), m."""
        return self.r_q[:, self.state_layout["pos"]]

    @property
    def time_s(self) -> np.ndarray:
        """Sample times, s, shape (N,)."""
        return self.t0_s + self.dt_s * np.arange(len(self.q_n))


@dataclass(frozen=True)
class BatchTubeResult:
    """:class:`TubeResult` arrays for B trajectories, padded to the longest (``lengths`` gives each N).

    Arrays have a leading batch axis; samples past ``lengths[b]`` are undefined.
    Use :meth:`item` for one trajectory as a :class:`TubeResult`.
    """

    lengths: np.ndarray
    t0_s: np.ndarray
    dt_s: float
    s_n: np.ndarray
    u_n: np.ndarray
    r_s: np.ndarray
    r_u: np.ndarray
    s_final: np.ndarray
    S_final: np.ndarray
    n_q: int
    uncertainty: UncertainParameters
    state_layout: Layout
    input_layout: Layout
    S: np.ndarray | None = None
    Theta: np.ndarray | None = None

    @property
    def q_n(self) -> np.ndarray:
        return self.s_n[..., : self.n_q]

    @property
    def r_q(self) -> np.ndarray:
        return self.r_s[..., : self.n_q]

    def item(self, b: int) -> TubeResult:
        n, nq = int(self.lengths[b]), self.n_q
        final = SensitivityConditions(
            self.s_final[b, :nq].copy(),
            self.s_final[b, nq:].copy(),
            self.S_final[b, :nq].copy(),
            self.S_final[b, nq:].copy(),
            float(self.t0_s[b] + n * self.dt_s),
        )
        sens = self.S is not None
        return TubeResult(
            t0_s=float(self.t0_s[b]),
            dt_s=self.dt_s,
            q_n=self.s_n[b, :n, :nq],
            xi_n=self.s_n[b, :n, nq:],
            u_n=self.u_n[b, :n],
            r_q=self.r_s[b, :n, :nq],
            r_xi=self.r_s[b, :n, nq:],
            r_u=self.r_u[b, :n],
            final=final,
            uncertainty=self.uncertainty,
            state_layout=self.state_layout,
            input_layout=self.input_layout,
            Pi=self.S[b, :n, :nq] if sens else None,
            Pi_xi=self.S[b, :n, nq:] if sens else None,
            Theta=self.Theta[b, :n] if sens else None,
        )


@dataclass(frozen=True)
class SimulationResult:
    """Closed-loop rollouts with true parameters (no sensitivity).

    Attributes
    ----------
    q : (B, N, n_q) plant states at the sample times;  xi : (B, N, n_ξ);  u : (B, N, n_u) inputs (unclipped);
    q_final : (B, n_q) state at t0 + N dt;  xi_final : (B, n_ξ).
    """

    q: np.ndarray
    xi: np.ndarray
    u: np.ndarray
    q_final: np.ndarray
    xi_final: np.ndarray


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of scalar-first quaternions."""
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    ])


@dataclass(frozen=True)
class ClosedLoop:
    """A robot/controller pair with its uncertain parameters, ready to compute tubes.

    Build with :func:`~flightsamp.systems.quadrotor.quadrotor_lee`, :func:`~flightsamp.systems.diff_drive.diff_drive_dfl`
    or :meth:`System.closed_loop <flightsamp.systems.base.System.closed_loop>`; what differs between robots comes from
    the :class:`~flightsamp.systems.base.System` hooks (kernel options, initial state, initial-state checks).

    Attributes
    ----------
    system : System  the robot/controller pair (:mod:`flightsamp.systems`).
    uncertainty : UncertainParameters  p (names), p_n, δp.
    nominal : QuadrotorParams | DiffDriveParams  all nominal parameters (p_n fills the uncertain ones).
    gains : LeeGains | DFLGains
    integrator : "euler" (one step per sample, the thesis) or "rk2", "rk3", "rk4" (continuous-time closed loop).
    substeps : int  Runge–Kutta sub-steps per sample (ignored by Euler).
    """

    system: object  # a flightsamp.systems.base.System (the systems package imports this module, not the reverse)
    uncertainty: UncertainParameters
    nominal: object
    gains: object
    integrator: str = DEFAULT_INTEGRATOR
    substeps: int = 1
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.integrator not in INTEGRATORS:
            raise ValueError(f"integrator must be one of {INTEGRATORS}, got {self.integrator!r}")
        if int(self.substeps) != self.substeps or self.substeps < 1:
            raise ValueError(f"substeps must be a positive integer, got {self.substeps}")
        if not isinstance(self.nominal, self.system.params_type):
            raise TypeError(f"nominal parameters must be {self.system.params_type.__name__}")
        if not isinstance(self.gains, self.system.gains_type):
            raise TypeError(f"gains must be {self.system.gains_type.__name__}")
        unc = self.uncertainty
        for n in unc.names:
            if n not in self.system.spec.param_fields and n not in self.system.initial_offsets:
                raise ValueError(
                    f"unknown uncertain parameter {n!r} for {self.system.spec.name}; "
                    f"known: {self.system.spec.param_fields + tuple(self.system.initial_offsets)}"
                )
        # model parameters first, initial-state offsets after: the order of Π's columns
        order = [unc.names.index(n) for n in unc.parameter_names + unc.initial_offset_names]
        if order != list(range(unc.n)):
            unc = UncertainParameters(tuple(unc.names[i] for i in order), unc.nominal[order], unc.delta[order], unc.set)
            object.__setattr__(self, "uncertainty", unc)
        params = unc.parameter_names
        object.__setattr__(self, "nominal", self.nominal.with_values(params, unc.nominal[: len(params)]))

    # ------------------------------------------------------------------ configuration helpers
    def with_options(self, **changes) -> ClosedLoop:
        """A copy with other ``integrator``, ``substeps``, ``gains``, ``uncertainty`` or ``nominal``."""
        kw = dict(
            system=self.system,
            uncertainty=self.uncertainty,
            nominal=self.nominal,
            gains=self.gains,
            integrator=self.integrator,
            substeps=self.substeps,
        )
        kw.update(changes)
        return ClosedLoop(**kw)

    @property
    def n_q(self) -> int:
        return self.system.state_layout.size

    @property
    def n_xi(self) -> int:
        return 0 if self.system.controller_layout is None else self.system.controller_layout.size

    @property
    def n_p(self) -> int:
        return self.uncertainty.n

    def kernels(self, with_tangents: bool = True):
        """The compiled kernels: tangents w.r.t. the model parameters, then the initial-state offsets."""
        hit = self._cache.get(with_tangents)  # fast path: every tubes() call asks
        if hit is not None:
            return hit
        hit = self._cache[with_tangents] = self._build_kernels(with_tangents)
        return hit

    def _kernel_args(self, with_tangents: bool) -> tuple[tuple[str, ...], int, tuple]:
        unc = self.uncertainty
        names = tuple(unc.parameter_names) if with_tangents else ()
        n_extra = len(unc.initial_offset_names) if with_tangents else 0
        return names, n_extra, self.system.kernel_options(self.nominal, unc.names)

    def _build_kernels(self, with_tangents: bool):
        names, n_extra, options = self._kernel_args(with_tangents)
        key = ("k", names, n_extra, options)
        if key not in self._cache:
            self._cache[key] = _kernels.build_kernels(self.system.spec, names, n_extra, options)
        return self._cache[key]

    def prefetch_kernels(self, with_tangents: bool = True) -> bool:
        """Start compiling the C part of :meth:`kernels` in the background (:func:`~flightsamp.sensitivity.kernels.prefetch_kernels`),
        for a command that will need them after other work (the planners: after the steering kernels' numba compile).
        Returns whether a compile started."""
        if with_tangents in self._cache:
            return False
        return _kernels.prefetch_kernels(self.system.spec, *self._kernel_args(with_tangents))

    def parameter_vector(self, true_params=None, gains=None) -> np.ndarray:
        """pv = [p (true), p_n, k_c] as the kernels read it."""
        spec = self.system.spec
        true_params = self.nominal if true_params is None else true_params
        gains = self.gains if gains is None else gains
        return np.concatenate(
            [true_params.vector(spec.param_fields), self.nominal.vector(spec.param_fields), np.asarray(gains.vector(), dtype=float)]
        )

    # ------------------------------------------------------------------ initial conditions
    def initial_conditions(self, trajectory: DesiredTrajectory) -> SensitivityConditions:
        """S₀ on the desired trajectory's first sample with zero sensitivity (a tree root)."""
        q0, xi0 = self.system.state_from_desired(trajectory.samples[0], self.nominal)
        Pi0 = np.zeros((self.n_q, self.n_p))
        n_par = len(self.uncertainty.parameter_names)
        for j, name in enumerate(self.uncertainty.initial_offset_names):
            Pi0[:, n_par + j] = self.offset_direction(q0, name)
        return SensitivityConditions(q0, xi0, Pi0, np.zeros((self.n_xi, self.n_p)), trajectory.t0_s)

    def offset_direction(self, q: np.ndarray, name: str) -> np.ndarray:
        """∂q/∂(offset ``name``) at state q: a unit vector, or ½ ρ ⊗ [0, e_j] for a small body rotation."""
        kind, index = self.system.initial_offsets[name]
        d = np.zeros(self.n_q)
        if kind == "add":
            d[index] = 1.0
        else:  # attitude: body-axis rotation
            e = np.zeros(3)
            e[index] = 0.5
            d[6:10] = _quat_mul(q[6:10], np.array([0.0, *e]))
        return d

    def apply_offsets(self, q: np.ndarray, names, values) -> np.ndarray:
        """The state q moved by initial-state offsets (additive; attitude ρ ⊗ exp(½ δθ))."""
        q = np.array(q, dtype=float)
        rot = np.zeros(3)
        for name, v in zip(names, values):
            kind, index = self.system.initial_offsets[name]
            if kind == "add":
                q[index] += v
            else:
                rot[index] = v
        if np.any(rot):
            angle = float(np.linalg.norm(rot))
            dq = np.array([math.cos(angle / 2), *(math.sin(angle / 2) * rot / angle)])
            q[6:10] = _quat_mul(q[6:10], dq)
        return q

    def _check_traj(self, trajectory: DesiredTrajectory) -> None:
        if not isinstance(trajectory, DesiredTrajectory):
            raise TypeError(f"expected a DesiredTrajectory, got {type(trajectory).__name__}")
        if trajectory.layout is not self.system.desired_layout:
            raise ValueError(f"{self.system.spec.name} tracks {self.system.desired_layout.name}, got {trajectory.layout.name}")

    def _check_conditions(self, S0: SensitivityConditions, check_values: bool = True) -> tuple[np.ndarray, np.ndarray]:
        if self.n_xi:
            s, S = S0.stacked()
        else:
            s, S = S0.state, S0.Pi
        ns = self.n_q + self.n_xi
        if s.shape != (ns,) or S.shape != (ns, self.n_p):
            raise ValueError(
                f"initial conditions must have a state of size {ns} and sensitivity ({ns}, {self.n_p}); got {s.shape}, {S.shape}"
            )
        if check_values:
            if not (math.isfinite(s.sum()) and math.isfinite(S.sum())):
                raise ValueError("initial conditions contain NaN or inf")
            self.system.check_initial_states(s[None, :])
        return np.ascontiguousarray(s, dtype=float), np.ascontiguousarray(S, dtype=float)

    def _stack_conditions(self, initial: list[SensitivityConditions]) -> tuple[np.ndarray, np.ndarray]:
        """(s₀, S₀) of a batch, shapes (B, n_s) and (B, n_s, n_p), validated once for the whole batch."""
        ns = self.n_q + self.n_xi
        try:
            if self.n_xi:
                s0 = np.stack([np.concatenate([ic.state, ic.controller_state]) for ic in initial])
                S0 = np.stack([np.vstack([ic.Pi, ic.Pi_xi]) for ic in initial])
            else:
                s0 = np.stack([ic.state for ic in initial])
                S0 = np.stack([ic.Pi for ic in initial])
        except ValueError:
            raise ValueError(f"every initial condition needs a state of size {ns} and sensitivity ({ns}, {self.n_p})") from None
        if s0.shape[1:] != (ns,) or S0.shape[1:] != (ns, self.n_p):
            raise ValueError(f"initial conditions must have a state of size {ns} and sensitivity ({ns}, {self.n_p})")
        return self._check_stacked(s0, S0)

    def _check_stacked(self, s0: np.ndarray, S0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Values of stacked initial conditions (B, n_s), (B, n_s, n_p): finite, and states the system's kernels can
        start from (:attr:`System.check_initial_states <flightsamp.systems.base.System.check_initial_states>`)."""
        if not (math.isfinite(s0.sum()) and math.isfinite(S0.sum())):
            raise ValueError("initial conditions contain NaN or inf")
        self.system.check_initial_states(s0)
        return np.ascontiguousarray(s0, dtype=float), np.ascontiguousarray(S0, dtype=float)

    def _nominal_vector(self) -> np.ndarray:
        if "pv" not in self._cache:
            self._cache["pv"] = self.parameter_vector()
            self._cache["w"], self._cache["box"] = self.radius_weights()
        return self._cache["pv"]

    def radius_weights(self) -> tuple[np.ndarray, bool]:
        """(w, box) as the kernels read them: the ellipsoid's w = δp² (r_i = √(Σ_j Π_ij² w_j), eq. 3.8), or the
        box's w = δp (r_i = Σ_j |Π_ij| w_j), after :attr:`uncertainty`'s ``set``."""
        unc = self.uncertainty
        return (unc.delta.copy(), True) if unc.set == "box" else (unc.delta**2, False)

    # ------------------------------------------------------------------ tubes
    def tubes(
        self, trajectory: DesiredTrajectory, initial: SensitivityConditions | None = None, store_sensitivity: bool = False
    ) -> TubeResult:
        """Nominal closed loop, sensitivities and tubes along ``trajectory`` from ``initial`` (S₀).

        Parameters
        ----------
        trajectory : DesiredTrajectory in the model's desired layout.
        initial : S₀ (default: the root conditions on the first desired sample, zero sensitivity).
        store_sensitivity : also return Π, Π_ξ and Θ at every sample.
        """
        if trajectory.layout is not self.system.desired_layout:
            self._check_traj(trajectory)
        initial = self.initial_conditions(trajectory) if initial is None else initial
        s0, S0 = self._check_conditions(initial, check_values=False)  # the kernel checks the values
        pv = self._nominal_vector()
        w, box = self._cache["w"], self._cache["box"]
        k = self.kernels()
        qd = trajectory.samples
        N, ns, nu, npar, nq = len(qd), len(s0), self.system.input_layout.size, self.n_p, self.n_q
        s_n, r_s = np.empty((2, N, ns))  # contiguous halves (the C kernels take raw row-major pointers)
        u_n, r_u = np.empty((2, N, nu))
        S_out = np.empty((N if store_sensitivity else 1, ns, npar))
        U_out = np.empty((N if store_sensitivity else 1, nu, npar))
        s_f = np.empty(ns)
        S_f = np.empty((ns, npar))
        dt = float(trajectory.dt_s)
        if self.integrator == "euler":
            status = k.euler(pv, qd, dt, s0, S0, w, box, s_n, u_n, r_s, r_u, S_out, U_out, store_sensitivity, s_f, S_f)
        else:
            status = getattr(k, self.integrator)(
                pv, qd, dt, self.substeps, s0, S0, w, box, s_n, u_n, r_s, r_u, S_out, U_out, store_sensitivity, s_f, S_f
            )
        if status:
            self._check_conditions(initial)  # raises the precise error
        final = SensitivityConditions(s_f[:nq], s_f[nq:], S_f[:nq], S_f[nq:], trajectory.t0_s + N * dt)
        return TubeResult(
            t0_s=trajectory.t0_s, dt_s=dt, q_n=s_n[:, :nq], xi_n=s_n[:, nq:], u_n=u_n, r_q=r_s[:, :nq], r_xi=r_s[:, nq:], r_u=r_u,
            final=final, uncertainty=self.uncertainty, state_layout=self.system.state_layout,
            input_layout=self.system.input_layout,
            Pi=S_out[:, :nq] if store_sensitivity else None,
            Pi_xi=S_out[:, nq:] if store_sensitivity else None,
            Theta=U_out if store_sensitivity else None,
        )

    def tubes_batch(
        self,
        trajectories,
        initial: list[SensitivityConditions] | None = None,
        store_sensitivity: bool = False,
        gains: list | None = None,
    ) -> BatchTubeResult:
        """Tubes of B desired trajectories (same dt; lengths may differ) in parallel.

        Parameters
        ----------
        trajectories : list of DesiredTrajectory.
        initial : list of S₀ (default: each trajectory's root conditions).
        store_sensitivity : also return S = [Π; Π_ξ] and Θ per sample.
        gains : optional list of per-trajectory gains (for gain optimisation).
        """
        if len(trajectories) == 0:
            raise ValueError("tubes_batch needs at least one trajectory")
        for t in trajectories:
            self._check_traj(t)
        dt = trajectories[0].dt_s
        if any(not math.isclose(t.dt_s, dt) for t in trajectories):
            raise ValueError("all trajectories of a batch must share dt")
        B = len(trajectories)
        lengths = np.array([len(t) for t in trajectories], dtype=np.int64)
        if np.all(lengths == lengths[0]):
            qd = np.stack([t.samples for t in trajectories])
        else:
            qd = np.zeros((B, lengths.max(), self.system.desired_layout.size))
            for b, t in enumerate(trajectories):
                qd[b, : lengths[b]] = t.samples
        initial = [self.initial_conditions(t) for t in trajectories] if initial is None else initial
        if len(initial) != B:
            raise ValueError(f"{B} trajectories but {len(initial)} initial conditions")
        s0, S0 = self._stack_conditions(initial)
        if gains is None:
            pv = np.broadcast_to(self._nominal_vector(), (B, self.system.spec.n_pv)).copy()
        else:
            pv = np.stack([self.parameter_vector(gains=g) for g in gains])
        return self._batch(qd, lengths, np.array([t.t0_s for t in trajectories]), dt, s0, S0, pv, store_sensitivity)

    def _batch(self, qd, lengths, t0_s, dt, s0, S0, pv, store, out=None) -> BatchTubeResult:
        res = self._run(qd, lengths, dt, s0, S0, pv, store, out=out)
        return BatchTubeResult(
            lengths=lengths, t0_s=t0_s, dt_s=float(dt), n_q=self.n_q, uncertainty=self.uncertainty,
            state_layout=self.system.state_layout, input_layout=self.system.input_layout, **res,
        )

    def tubes_batch_arrays(
        self,
        qd: np.ndarray,
        s0: np.ndarray,
        S0: np.ndarray,
        dt_s: float,
        lengths: np.ndarray | None = None,
        t0_s: np.ndarray | None = None,
        store_sensitivity: bool = False,
        out: BatchTubeResult | None = None,
    ) -> BatchTubeResult:
        """:meth:`tubes_batch` on stacked arrays, for callers that evaluate batches in a loop (planners,
        optimisers).

        Parameters
        ----------
        qd : (B, N, n_d) desired samples (rows past ``lengths[b]`` ignored).
        s0 : (B, n_s) initial [q, ξ];  S0 : (B, n_s, n_p) initial [Π; Π_ξ].
        dt_s : sample period, s.  lengths : (B,) samples per trajectory (default N).  t0_s : (B,) start times.
        out : a previous result of the same shapes whose arrays are **overwritten** and returned (no new
            memory: fresh pages cost about as much as the kernel itself at B = 512). Don't keep using a
            result you pass as ``out``.
        """
        qd = np.ascontiguousarray(qd, dtype=float)
        B, N = qd.shape[0], qd.shape[1]
        if qd.ndim != 3 or qd.shape[2] != self.system.desired_layout.size:
            raise ValueError(f"qd must have shape (B, N, {self.system.desired_layout.size}), got {qd.shape}")
        if not math.isfinite(qd.sum()):
            raise ValueError("desired samples contain NaN or inf")
        ns = self.n_q + self.n_xi
        s0 = np.ascontiguousarray(s0, dtype=float)
        S0 = np.ascontiguousarray(S0, dtype=float)
        if s0.shape != (B, ns) or S0.shape != (B, ns, self.n_p):
            raise ValueError(f"s0 and S0 must have shapes ({B}, {ns}) and ({B}, {ns}, {self.n_p}), got {s0.shape}, {S0.shape}")
        lengths = np.full(B, N, dtype=np.int64) if lengths is None else np.asarray(lengths, dtype=np.int64)
        if lengths.shape != (B,) or lengths.min() < 1 or lengths.max() > N:
            raise ValueError(f"lengths must be {B} integers in [1, {N}]")
        s0, S0 = self._check_stacked(s0, S0)
        pv = np.ascontiguousarray(np.broadcast_to(self._nominal_vector(), (B, self.system.spec.n_pv)))
        t0 = np.zeros(B) if t0_s is None else np.asarray(t0_s, dtype=float)
        return self._batch(qd, lengths, t0, dt_s, s0, S0, pv, store_sensitivity, out=out)

    def _run(self, qd, lengths, dt, s0, S0, pv, store, with_tangents=True, out: BatchTubeResult | None = None):
        k = self.kernels(with_tangents)
        B, N = qd.shape[0], qd.shape[1]
        ns, nu = s0.shape[1], self.system.input_layout.size
        npar = S0.shape[2]
        w, box = self.radius_weights() if with_tangents else (np.zeros(0), False)
        shapes = {"s_n": (B, N, ns), "u_n": (B, N, nu), "r_s": (B, N, ns), "r_u": (B, N, nu), "s_final": (B, ns), "S_final": (B, ns, npar)}
        reuse = out is not None and all(getattr(out, n).shape == sh for n, sh in shapes.items())
        if reuse and store and (out.S is None or out.S.shape != (B, N, ns, npar)):
            reuse = False
        if reuse:
            s_n, u_n, r_s, r_u, s_f, S_f = (getattr(out, n) for n in shapes)
            S_out = out.S if store else np.empty((B, 1, ns, npar))
            U_out = out.Theta if store else np.empty((B, 1, nu, npar))
        else:
            s_n, u_n, r_s, r_u, s_f, S_f = (np.empty(sh) for sh in shapes.values())
            S_out = np.empty((B, N if store else 1, ns, npar))
            U_out = np.empty((B, N if store else 1, nu, npar))
        dt = float(dt)
        if B == 1:  # no thread-pool launch for a single trajectory: the dedicated path
            n = int(lengths[0])
            args = (s0[0], S0[0], w, box, s_n[0, :n], u_n[0, :n], r_s[0, :n], r_u[0, :n], S_out[0], U_out[0], store, s_f[0], S_f[0])
            if self.integrator == "euler":
                k.euler(pv[0], qd[0, :n], dt, *args)
            else:
                getattr(k, self.integrator)(pv[0], qd[0, :n], dt, int(self.substeps), *args)
        elif self.integrator == "euler":
            k.euler_batch(pv, qd, lengths, dt, s0, S0, w, box, s_n, u_n, r_s, r_u, S_out, U_out, store, s_f, S_f)
        else:
            getattr(k, self.integrator + "_batch")(
                pv, qd, lengths, dt, int(self.substeps), s0, S0, w, box, s_n, u_n, r_s, r_u, S_out, U_out, store, s_f, S_f
            )
        return dict(s_n=s_n, u_n=u_n, r_s=r_s, r_u=r_u, s_final=s_f, S_final=S_f,
                    S=S_out if store else None, Theta=U_out if store else None)

    def augmented_ode(self, trajectory: DesiredTrajectory, initial: SensitivityConditions | None = None):
        """The continuous-time augmented ODE [s; vec(S)]' = [F; ∂F/∂s S + ∂F/∂p] (eq. 3.4) along ``trajectory``
        (desired state linearly interpolated, as the Runge–Kutta kernels), for an independent integrator such as
        scipy's ``solve_ivp``. Returns ``(f, y0)`` with f(t, y), t measured from the first sample."""
        k = self.kernels()
        pv = self.parameter_vector()
        qd = trajectory.samples
        n_s, n_p, n_u = self.n_q + self.n_xi, self.n_p, self.system.input_layout.size
        sdot, Sdot, u, U = np.empty(n_s), np.empty((n_s, n_p)), np.empty(n_u), np.empty((n_u, n_p))
        last, dt = len(trajectory) - 1, trajectory.dt_s

        def f(t, y):
            kf = min(int(t / dt), last)
            kb = min(kf + 1, last)
            tau = t / dt - kf
            k.rhs_jit(pv, y[:n_s].copy(), y[n_s:].reshape(n_s, n_p).copy(), qd[kf] + tau * (qd[kb] - qd[kf]), sdot, Sdot, u, U)
            return np.concatenate([sdot, Sdot.ravel()])

        s0, S0 = (self.initial_conditions(trajectory) if initial is None else initial).stacked()
        return f, np.concatenate([s0, S0.ravel()])

    # ------------------------------------------------------------------ simulation with true parameters
    def simulate(
        self, trajectory: DesiredTrajectory, true_params: np.ndarray, initial: SensitivityConditions | None = None,
        gains=None,
    ) -> SimulationResult:
        """Closed-loop rollouts with true uncertain parameters ``true_params`` (B, n_p) (controller on p_n).

        The same scheme (integrator, sub-steps) as :meth:`tubes`, without tangents, B rollouts in parallel.
        """
        self._check_traj(trajectory)
        P = np.atleast_2d(np.asarray(true_params, dtype=float))
        if P.shape[1] != self.n_p or not np.all(np.isfinite(P)):
            raise ValueError(f"true parameters must be a finite array of shape (B, {self.n_p}), got {P.shape}")
        B = P.shape[0]
        initial = self.initial_conditions(trajectory) if initial is None else initial
        s0, _ = self._check_conditions(initial)
        unc = self.uncertainty
        n_par = len(unc.parameter_names)
        pv = np.stack([self.parameter_vector(self.nominal.with_values(unc.parameter_names, p[:n_par]), gains) for p in P])
        s0b = np.broadcast_to(s0, (B, len(s0))).copy()
        if unc.initial_offset_names:
            for b in range(B):
                s0b[b, : self.n_q] = self.apply_offsets(s0[: self.n_q], unc.initial_offset_names, P[b, n_par:])
        qd = np.broadcast_to(trajectory.samples, (B, *trajectory.samples.shape)).copy()
        res = self._run(
            qd, np.full(B, len(trajectory), dtype=np.int64), trajectory.dt_s, s0b,
            np.zeros((B, len(s0), 0)), pv, False, with_tangents=False,
        )
        nq = self.n_q
        return SimulationResult(
            res["s_n"][..., :nq], res["s_n"][..., nq:], res["u_n"], res["s_final"][:, :nq], res["s_final"][:, nq:]
        )

    def simulate_arrays(self, qd: np.ndarray, s0: np.ndarray, dt_s: float, true_params, gains=None, lengths=None):
        """Closed-loop rollouts on stacked arrays with *full* true parameter sets (controller on p_n).

        Unlike :meth:`simulate`, each rollout's true plant is a whole parameter object
        (:class:`~flightsamp.dynamics.params.QuadrotorParams` …), so any model field can differ from p_n, not only the
        uncertain ones: e.g. a payload attached mid-flight moves the CoM height x_cz as well.

        Parameters
        ----------
        qd : (B, N, n_d) desired samples (rows past ``lengths[b]`` ignored).  s0 : (B, n_s) initial [q, ξ].
        dt_s : sample period, s.  true_params : B parameter objects.  gains : None (the closed loop's) or B gain sets.
        lengths : (B,) samples per rollout (default N).

        Returns
        -------
        (states (B, N, n_s) [q, ξ] at the samples (row 0 is s0), inputs u (B, N, n_u), unclipped); rows past
        ``lengths[b]`` undefined.
        """
        qd = np.ascontiguousarray(qd, dtype=float)
        if qd.ndim != 3 or qd.shape[2] != self.system.desired_layout.size or not math.isfinite(qd.sum()):
            raise ValueError(f"qd must be finite with shape (B, N, {self.system.desired_layout.size}), got {qd.shape}")
        B, N = qd.shape[:2]
        s0 = np.ascontiguousarray(s0, dtype=float)
        if s0.shape != (B, self.n_q + self.n_xi) or len(true_params) != B:
            raise ValueError(f"s0 must have shape ({B}, {self.n_q + self.n_xi}) and true_params {B} entries")
        gains = [None] * B if gains is None else list(gains)
        pv = np.stack([self.parameter_vector(p, g) for p, g in zip(true_params, gains)])
        lengths = np.full(B, N, dtype=np.int64) if lengths is None else np.asarray(lengths, dtype=np.int64)
        res = self._run(qd, lengths, float(dt_s), s0, np.zeros((B, s0.shape[1], 0)), pv, False, with_tangents=False)
        return res["s_n"], res["u_n"]
