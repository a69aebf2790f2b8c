'''The one RK4/ZOH rollout driver of the simulators' generated kernels (:mod:`flightsamp.sim.kernels`, :mod:`flightsamp.sim.diff_drive`).

:data:`DRIVER` is numba source appended to each simulator's generated module. One rollout integrates the plant
x (``NX`` states) and an optional controller state ξ (``NXI`` states, 0 for a static controller):

- RK4 (or explicit Euler) with step h = 1 / rate, the desired state from the model's ``desired_at``;
- the controller either at its own rate with zero-order hold (every ``ctrl_every`` steps; ξ then advances by one
  explicit Euler step of the controller period h · ctrl_every at every tick, a digital controller's integrators,
  recorded before the step), or evaluated at every stage (``ctrl_every = 0``) with [x, ξ] integrated together: the
  core engine's continuous-time closed loop;
- commands clipped to [u_min, u_max] (optional), every out-of-limit command counted as saturation;
- optional first-order actuator lag u̇ = (u_cmd − u)/τ, integrated with the state;
- optional measurement latency (whole steps) and noise, pre-drawn per controller tick by the caller.

Every model module defines, before the driver: the constants ``NX``, ``NXI``, ``NU``, ``ND``, ``NAUX`` and
``FASTMATH``, and the numba functions

- ``plant(b, x, u, xdot)``: ẋ of the true body ``b``;
- ``controller(pn, k, y, xi, qi, xid, u)``: ξ̇ into ``xid`` and the raw command into ``u`` from the measured state y;
- ``desired_at(qd, i, c, S, qi)``: the desired state at time (i + c) h;
- ``measure(y, nz)``: one tick's noise ``nz`` applied to the measured state y;
- ``start(x, b, ext, aux)``: before the first step (``aux``: ``NAUX`` scratch floats of the model);
- ``post_step(x, xi, b, i, ext, aux)``: after step i → i + 1; False (state untouched) when the rollout diverged,
  else its own post-processing (normalisation, events that change the body ``b`` in place) and True;
- ``finish(b, ext)``: after the last step;
- ``ext_at(ext, bi)``: the per-rollout part of the model's extra arrays ``ext`` (a tuple) in a batch.

``rollouts`` runs a batch in parallel (``numba.prange``, one rollout per iteration, no cross-rollout reduction: the
results do not depend on the thread count). ``info`` gets :data:`INFO_FIELDS`.
'''

#: Columns of the per-rollout info array.
INFO_FIELDS = ("n_saturated", "first_saturation_step", "u_min_commanded", "u_max_commanded", "diverged_step")

DRIVER = '''

@numba.njit(cache=True, nogil=True, error_model="numpy", fastmath=FASTMATH)
def command(pn, k, y, xi, qi, clip, u_min, u_max, xid, uraw, ucmd):
    # One controller evaluation (xi_dot and the command); returns whether the raw command leaves the limits.
    controller(pn, k, y, xi, qi, xid, uraw)
    sat = False
    for j in range(NU):
        v = uraw[j]
        if not (v >= u_min[j] and v <= u_max[j]):
            sat = True
        if clip:
            v = min(max(v, u_min[j]), u_max[j])
        ucmd[j] = v
    return sat


@numba.njit(cache=True, nogil=True, error_model="numpy", fastmath=FASTMATH)
def account(info, i, sat, uraw):
    # The saturation bookkeeping of one controller evaluation at step i into info (INFO_FIELDS): the lowest and
    # highest raw command seen, and, when the command left the limits, the count and the first such step.
    for j in range(NU):
        info[2] = min(info[2], uraw[j])
        info[3] = max(info[3], uraw[j])
    if sat:
        info[0] += 1.0
        if info[1] < 0.0:
            info[1] = i


@numba.njit(cache=True, nogil=True, error_model="numpy", fastmath=FASTMATH)
def rollout(s0, qd, S, n_steps, h, rk4, ctrl_every, clip, body0, pn, k, u_min, u_max, motor_tau,
            noise, latency, rec_every, out_x, out_xi, out_u, info, ext):
    x = np.empty(NX)
    xi = np.empty(NXI)
    for j in range(NX):
        x[j] = s0[j]
    for j in range(NXI):
        xi[j] = s0[NX + j]
    b = body0.copy()
    lag = motor_tau > 0.0
    hc = h * ctrl_every
    xs = np.empty(NX)
    xis = np.empty(NXI)
    ks = np.empty((4, NX))
    kxi = np.zeros((4, NXI))
    w = np.zeros(NU)
    ws = np.empty(NU)
    kw = np.zeros((4, NU))
    qi = np.empty(ND)
    y = np.empty(NX)
    xid = np.zeros(NXI)
    uraw = np.empty(NU)
    ucmd = np.zeros(NU)
    uin = np.empty(NU)
    aux = np.empty(NAUX)
    hist = np.empty((latency + 1, NX))
    for r in range(latency + 1):
        for j in range(NX):
            hist[r, j] = x[j]
    start(x, b, ext, aux)
    n_stages = 4 if rk4 else 1
    info[0] = 0.0
    info[1] = -1.0
    info[2] = np.inf
    info[3] = -np.inf
    diverged = -1
    tick = 0
    n_noise = noise.shape[0]
    for i in range(n_steps + 1):
        ticked = ctrl_every > 0 and i % ctrl_every == 0
        if ticked:
            slot = i % (latency + 1)
            for j in range(NX):
                hist[slot, j] = x[j]
            old = (i + 1) % (latency + 1)
            for j in range(NX):
                y[j] = hist[old, j]
            if tick < n_noise:
                measure(y, noise[tick])
            desired_at(qd, i, 0.0, S, qi)
            sat = command(pn, k, y, xi, qi, clip, u_min, u_max, xid, uraw, ucmd)
            tick += 1
            if i < n_steps:
                account(info, i, sat, uraw)
            if i == 0 and lag:
                for j in range(NU):
                    w[j] = ucmd[j]
        if i % rec_every == 0:
            r = i // rec_every
            for j in range(NX):
                out_x[r, j] = x[j]
            for j in range(NXI):
                out_xi[r, j] = xi[j]
            if ctrl_every > 0:
                for j in range(NU):
                    out_u[r, j] = w[j] if lag else ucmd[j]
        if i == n_steps:
            break
        if ticked:  # the controller's integrators: one Euler step of its period (recorded before)
            for j in range(NXI):
                xi[j] += hc * xid[j]
        for st in range(n_stages):
            if st == 0:
                a = 0.0
                c = 0.0
            elif st == 3:
                a = h
                c = 1.0
            else:
                a = 0.5 * h
                c = 0.5
            if st == 0:
                for j in range(NX):
                    xs[j] = x[j]
                for j in range(NXI):
                    xis[j] = xi[j]
                for j in range(NU):
                    ws[j] = w[j]
            else:
                for j in range(NX):
                    xs[j] = x[j] + a * ks[st - 1, j]
                for j in range(NXI):
                    xis[j] = xi[j] + a * kxi[st - 1, j]
                for j in range(NU):
                    ws[j] = w[j] + a * kw[st - 1, j]
            if ctrl_every == 0:
                desired_at(qd, i, c, S, qi)
                sat = command(pn, k, xs, xis, qi, clip, u_min, u_max, xid, uraw, ucmd)
                for j in range(NXI):
                    kxi[st, j] = xid[j]
                if st == 0:
                    if i == 0 and lag:
                        for j in range(NU):
                            w[j] = ucmd[j]
                            ws[j] = ucmd[j]
                    account(info, i, sat, uraw)
                    if i % rec_every == 0:
                        for j in range(NU):
                            out_u[i // rec_every, j] = ws[j] if lag else ucmd[j]
            for j in range(NU):
                uin[j] = ws[j] if lag else ucmd[j]
            plant(b, xs, uin, ks[st])
            if lag:
                for j in range(NU):
                    kw[st, j] = (ucmd[j] - ws[j]) / motor_tau
        if rk4:
            for j in range(NX):
                x[j] += h / 6.0 * (ks[0, j] + 2.0 * ks[1, j] + 2.0 * ks[2, j] + ks[3, j])
            if ctrl_every == 0:
                for j in range(NXI):
                    xi[j] += h / 6.0 * (kxi[0, j] + 2.0 * kxi[1, j] + 2.0 * kxi[2, j] + kxi[3, j])
            if lag:
                for j in range(NU):
                    w[j] += h / 6.0 * (kw[0, j] + 2.0 * kw[1, j] + 2.0 * kw[2, j] + kw[3, j])
        else:
            for j in range(NX):
                x[j] += h * ks[0, j]
            if ctrl_every == 0:
                for j in range(NXI):
                    xi[j] += h * kxi[0, j]
            if lag:
                for j in range(NU):
                    w[j] += h * kw[0, j]
        if not post_step(x, xi, b, i, ext, aux):
            diverged = i + 1
            break
    info[4] = diverged
    finish(b, ext)


@numba.njit(cache=True, parallel=True, error_model="numpy", fastmath=FASTMATH)
def rollouts(s0, qd, S, n_steps, h, rk4, ctrl_every, clip, bodies, pn, k, u_min, u_max, motor_tau,
             noise, latency, rec_every, out_x, out_xi, out_u, info, ext):
    for bi in numba.prange(s0.shape[0]):
        rollout(s0[bi], qd, S, n_steps, h, rk4, ctrl_every, clip, bodies[bi], pn, k, u_min, u_max, motor_tau,
                noise[bi], latency, rec_every, out_x[bi], out_xi[bi], out_u[bi], info[bi], ext_at(ext, bi))
'''
