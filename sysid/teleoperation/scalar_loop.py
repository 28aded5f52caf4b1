"""The tick loop of one closed-loop run (a batch of one), as straight-line Python on float locals.

:func:`sysid.teleoperation.simulate.simulate` runs a single run through :func:`run`. The loop does exactly the
arithmetic of :meth:`sysid.teleoperation.controller.Controller.step` and of the plant update in
:func:`reference_loop` (the reference loop :func:`reference_loop`, which calls ``Controller.step``), in the same
order, so the two give bit-identical traces (``tests/test_simulate.py`` checks it). What makes it
fast is only how the work is laid out:

* every matrix entry, filter coefficient and filter state is a local variable (no attribute
  lookups, no subscripts of nested lists, no numpy scalars);
* the controller is inlined, and the loop's source is generated once per *configuration* (filter
  orders, delay, which terms are non-zero, which signals are recorded) so that absent terms cost
  nothing: an identity filter is ``y = x`` (b0 = 1, exact), zero damping drops ``- 0 * dv``
  (exact up to the sign of a zero), a unit ``mu`` drops ``1.0 *``;
* the delay line of d <= 4 ticks is d locals, a longer one a ring buffer;
* the recorded signals go into preallocated lists; signals that are functions of recorded ones
  (the hand's force, the intended path) are formed afterwards with numpy, which does the same
  IEEE operations element by element.

Notes
-----
Quantisation q(x) = res round(x / res) uses the round-to-nearest-even of the float unit instead of
``round()``: for |y| < 2^51, (y + 1.5 2^52) - 1.5 2^52 is y rounded to the nearest integer, ties to
even, exactly what ``round(y)`` returns (the sum lies in [2^52, 2^53), where the float spacing is 1,
and 1.5 2^52 is even). The loop uses it only where |y| is bounded below 2^51 for every value that
can pass the controller's range checks (``position_range_m`` / encoder step, ``force_limit_n`` /
DAC step, both checked below 2^50 when the loop is built); a sensor value beyond that range latches
the safe state either way, so the outcome is the same. It also turns a NaN position into a NaN
measurement (the safe state) where ``round()`` would raise.
"""

from __future__ import annotations

import numpy as np

from sysid.errors import ParameterError
from sysid.teleoperation.controller import Controller
from sysid.teleoperation.plant import advance_slave, wall_contact
from sysid.trace import TRACE_SIGNALS

_MAGIC = 6755399441055744.0  # 1.5 * 2**52


_TRICK_LIMIT = 2.0**50


_UNROLL_DELAY = 4


_CACHE: dict = {}


def _tdf2_lines(tag: str, order: int, x: str, y: str) -> list[str]:
    """One transposed-direct-form-II step, unrolled (the order of operations of controller._tdf2)."""
    if order == 0:
        return [f"{y} = {tag}b0 * {x}"]
    lines = [f"{y} = {tag}z0 + {tag}b0 * {x}"]
    for i in range(order - 1):
        lines.append(f"{tag}z{i} = {tag}z{i + 1} + {tag}b{i + 1} * {x} - {tag}a{i + 1} * {y}")
    lines.append(f"{tag}z{order - 1} = {tag}b{order} * {x} - {tag}a{order} * {y}")
    return lines


def _quant(x: str, res: str, mode: str) -> str:
    if mode == "none":
        return x
    if mode == "trick":
        return f"{res} * (({x} / {res} + MAGIC) - MAGIC)"
    return f"{res} * round({x} / {res})"


def _source(key) -> str:
    """The loop's source for one configuration (see :func:`run` for the meaning of ``key``)."""
    (d, n_force, n_cancel, n_command, ident_force, ident_command, has_cancel, damped, unit_mu, q_m, q_s,
     q_dac, sensor_noise, act_noise, fault_inject, bilateral, rec, with_progress) = key
    L = []
    ind = "    "

    def emit(level, text):
        L.append(ind * level + text)

    emit(0, "def loop(P):")
    names = sorted(_param_names(key))
    for nm in names:
        emit(1, f"{nm} = P[{nm!r}]")
    emit(1, "n = P['n']")
    emit(1, "x0, x1, x2, x3, p, v = P['x0'], P['x1'], P['x2'], P['x3'], P['p'], P['v']")
    for tag, order in (("f", n_force), ("c", n_cancel if has_cancel else 0), ("m", n_command)):
        for i in range(order):
            emit(1, f"{tag}z{i} = 0.0")
    if d <= _UNROLL_DELAY:
        for i in range(d):
            emit(1, f"qF{i} = 0.0")
            emit(1, f"qu{i} = 0.0")
    else:
        emit(1, "ringF = [0.0] * d")
        emit(1, "ringu = [0.0] * d")
    emit(1, "fault = False")
    emit(1, "fault_tick = -1")
    emit(1, "sat = 0")
    emit(1, "xm_prev = 0.0")
    emit(1, "e_prev = 0.0")
    emit(1, "substep = P['substep']")
    for sig in rec:
        emit(1, f"r_{sig} = [0.0] * n")
    if not bilateral:
        emit(1, "fc = ke * p + be * v if p > 0 else 0.0")
        emit(1, "inc = p > 0 and fc > 0")
    emit(1, "block = P['block']")
    emit(1, "if n > 0:")  # the first tick, peeled: the controller starts its histories there
    emit(2, "k = 0")
    for line in _body(key, True):
        emit(2, line)
    emit(1, "for k0 in range(0, n, block):")
    emit(2, "for k in range(max(k0, 1), min(k0 + block, n)):")
    for line in _body(key, False):
        emit(3, line)
    if with_progress:
        emit(2, "progress(min(k0 + block, n) - k0)")
    emit(1, "rec = {" + ", ".join(f"{s!r}: r_{s}" for s in rec) + "}")
    emit(1, "return rec, fault, fault_tick, sat")
    return "\n".join(L) + "\n"


def _body(key, first: bool) -> list[str]:
    (d, n_force, n_cancel, n_command, ident_force, ident_command, has_cancel, damped, unit_mu, q_m, q_s,
     q_dac, sensor_noise, act_noise, fault_inject, bilateral, rec, with_progress) = key
    B = []
    # Sensors at kT.
    if bilateral:
        B.append("Fc = ke * p + be * v")
    else:
        B.append("Fc = fc if inc else 0.0")
    B.append("Fs = Fc + sn[k]" if sensor_noise else "Fs = Fc")
    if fault_inject:
        B.append("if k == fault_at_tick:")
        B.append("    Fs = NAN")
    B.append("xs_true = p + xw")
    B.append(f"xm = {_quant('x0', 'enc_m', q_m)}")
    B.append(f"xs = {_quant('xs_true', 'enc_s', q_s)}")
    # The controller (Controller.step), inlined.
    B.append("if fault or not (npr <= xm <= pr and npr <= xs <= pr and nfr <= Fs <= fr):")
    B.append("    if not fault:")
    B.append("        fault = True")
    B.append("        fault_tick = k")
    B.append("    F = 0.0")
    B.append("    u = 0.0")
    B.append("    xc = 0.0")
    B.append("    xhat = 0.0")
    B.append("else:")
    C = []
    if first and damped:  # Controller.step's first tick: no velocity yet, no error history
        C.append("xm_prev = xm")
    if ident_force:
        y = "Fs"
    else:
        C.extend(_tdf2_lines("f", n_force, "Fs", "yf"))
        y = "yf"
    C.append(f"F = nlam * {y} - damp_fs * (xm - xm_prev)" if damped else f"F = nlam * {y}")
    C.append("if F > lim or F < nlim:")
    C.append("    F = lim if F > 0 else nlim")
    C.append("    sat += 1")
    if d == 0:
        C.append("applied = F")
    elif d <= _UNROLL_DELAY:
        C.append("applied = qF0")
    else:
        C.append("applied = ringF[k % d]")
    if has_cancel:
        C.extend(_tdf2_lines("c", n_cancel, "applied", "xhat"))
        xin = "xm - xhat"
    else:
        C.append("xhat = 0.0")
        xin = "xm"
    xin = f"({xin})" if unit_mu else f"mu * ({xin})"
    if ident_command:
        C.append(f"xc = {xin}")
    else:
        C.append(f"xcin = {xin}")
        C.extend(_tdf2_lines("m", n_command, "xcin", "xc"))
    C.append("e = xc - xs")
    if first:
        C.append("e_prev = e")
    C.append("u = kp * e + kd_fs * (e - e_prev)")
    C.append("if u > slim or u < nslim:")
    C.append("    u = slim if u > 0 else nslim")
    if damped:
        C.append("xm_prev = xm")
    C.append("e_prev = e")
    B.extend("    " + c for c in C)
    # The hardware: the delay line, the DAC, the actuator noise.
    if d == 0:
        B.append("F_app = F")
        B.append("u_app = u")
    elif d <= _UNROLL_DELAY:
        B.append("F_app = qF0")
        B.append("u_app = qu0")
        for i in range(d - 1):
            B.append(f"qF{i} = qF{i + 1}")
            B.append(f"qu{i} = qu{i + 1}")
        B.append(f"qF{d - 1} = F")
        B.append(f"qu{d - 1} = u")
    else:
        B.append("i = k % d")
        B.append("F_app = ringF[i]")
        B.append("ringF[i] = F")
        B.append("u_app = ringu[i]")
        B.append("ringu[i] = u")
    B.append(f"Fa = {_quant('F_app', 'dac', q_dac)}")
    B.append("Fa = flim if Fa > flim else (nflim if Fa < nflim else Fa)")
    if act_noise:
        B.append("Fa += an[k]")
    stores = {
        "master_position_m": "x0", "handle_position_m": "x2", "slave_position_m": "xs_true",
        "slave_command_m": "xc", "sensed_force_n": "Fs", "feedback_force_n": "Fa", "contact_force_n": "Fc",
        "cancel_estimate_m": "xhat", "_vh": "x3",
    }
    for sig in rec:
        B.append(f"r_{sig}[k] = {stores[sig]}")
    # The plant over [kT, (k+1)T): master with the hand (exact ZOH), then the slave.
    B.append("x0, x1, x2, x3 = (")
    for i in range(4):
        B.append(f"    a{i}0 * x0 + a{i}1 * x1 + a{i}2 * x2 + a{i}3 * x3 + bf{i} * Fa + dr{i}[k],")
    B.append(")")
    if bilateral:
        B.append("p, v = c00 * p + c01 * v + c02 * u_app, c10 * p + c11 * v + c12 * u_app")
    else:
        B.append("if inc:")
        B.append("    p1, v1 = c00 * p + c01 * v + c02 * u_app, c10 * p + c11 * v + c12 * u_app")
        B.append("else:")
        B.append("    p1, v1 = f00 * p + f01 * v + f02 * u_app, f10 * p + f11 * v + f12 * u_app")
        B.append("if p1 > 0:")
        B.append("    fc = ke * p1 + be * v1")
        B.append("    inc1 = fc > 0")
        B.append("else:")
        B.append("    inc1 = False")
        B.append("if inc1 != inc:")  # the mode switched within the period: redo it in sub-steps
        B.append("    p1, v1 = substep(p, v, u_app)")
        B.append("    if p1 > 0:")
        B.append("        fc = ke * p1 + be * v1")
        B.append("        inc1 = fc > 0")
        B.append("    else:")
        B.append("        inc1 = False")
        B.append("p, v, inc = p1, v1, inc1")
    return B


def _param_names(key) -> set:
    (d, n_force, n_cancel, n_command, ident_force, ident_command, has_cancel, damped, unit_mu, q_m, q_s,
     q_dac, sensor_noise, act_noise, fault_inject, bilateral, rec, with_progress) = key
    names = {"nlam", "lim", "nlim", "slim", "nslim", "kp", "kd_fs", "pr", "npr", "fr", "nfr", "xw", "flim", "nflim",
             "ke", "be", "MAGIC", "NAN"}
    names |= {f"a{i}{j}" for i in range(4) for j in range(4)} | {f"bf{i}" for i in range(4)}
    names |= {f"dr{i}" for i in range(4)}
    names |= {f"c{i}{j}" for i in range(2) for j in range(3)} | {f"f{i}{j}" for i in range(2) for j in range(3)}
    if d > _UNROLL_DELAY:
        names.add("d")
    if q_m != "none":
        names.add("enc_m")
    if q_s != "none":
        names.add("enc_s")
    if q_dac != "none":
        names.add("dac")
    if damped:
        names.add("damp_fs")
    if not unit_mu:
        names.add("mu")
    if sensor_noise:
        names.add("sn")
    if act_noise:
        names.add("an")
    if fault_inject:
        names.add("fault_at_tick")
    if with_progress:
        names.add("progress")
    for tag, order, used in (("f", n_force, not ident_force), ("c", n_cancel, has_cancel),
                             ("m", n_command, not ident_command)):
        if used:
            names |= {f"{tag}b{i}" for i in range(order + 1)} | {f"{tag}a{i}" for i in range(1, order + 1)}
    return names


def _compiled(key):
    fn = _CACHE.get(key)
    if fn is None:
        ns: dict = {}
        exec(compile(_source(key), f"<sysid.teleoperation.scalar_loop {len(_CACHE)}>", "exec"), ns)
        fn = _CACHE[key] = ns["loop"]
    return fn


def _qmode(res: float, bound: float) -> str:
    if res <= 0:
        return "none"
    return "trick" if bound / res < _TRICK_LIMIT else "round"


def run(ctrl: Controller, *, n, Ad, Bd, drive, X0, p0, mats, substep, ke, be, xw, enc_m, enc_s, dac, flim,
        sensor_noise, act_noise, fault_at_tick, bilateral, record, progress):
    """Run ``n`` ticks of one closed loop with the scalar controller ``ctrl``'s settings.

    Returns ``(signals, fault, fault_tick, saturated_ticks)``; ``signals`` maps each name in
    ``record`` to a list of ``n`` floats (``hand_force_n`` and ``intended_position_m`` are not
    formed here: the caller records ``handle_position_m`` and the handle's velocity ``_vh``).
    ``substep(p, v, u)`` redoes a period whose contact mode switched.
    """
    if ctrl.batch:
        raise ParameterError(f"scalar_loop.run needs a scalar Controller (got a batch of {ctrl.n})")
    fb, fa = ctrl._force
    cb, ca = ctrl._cancel
    mb, ma = ctrl._command
    ident_force = len(fb) == 1 and fb[0] == 1.0
    ident_command = len(mb) == 1 and mb[0] == 1.0
    rec = tuple(record)
    key = (ctrl.delay_samples, len(fb) - 1, len(cb) - 1, len(mb) - 1, ident_force, ident_command, ctrl.has_cancel,
           ctrl._damp_fs != 0.0, ctrl.mu == 1.0, _qmode(enc_m, ctrl.position_range_m),
           _qmode(enc_s, ctrl.position_range_m), _qmode(dac, ctrl.force_limit_n), sensor_noise is not None,
           act_noise is not None, fault_at_tick is not None, bool(bilateral), rec, progress is not None)
    P = {
        "n": int(n), "nlam": -ctrl.lam, "lim": ctrl.force_limit_n, "nlim": -ctrl.force_limit_n,
        "slim": ctrl.slave_force_limit_n, "nslim": -ctrl.slave_force_limit_n, "kp": ctrl.kp, "kd_fs": ctrl.kd_fs,
        "pr": ctrl.position_range_m, "npr": -ctrl.position_range_m, "fr": ctrl.force_range_n,
        "nfr": -ctrl.force_range_n, "xw": float(xw), "flim": float(flim), "nflim": -float(flim), "ke": float(ke),
        "be": float(be), "MAGIC": _MAGIC, "NAN": float("nan"),
        "enc_m": float(enc_m), "enc_s": float(enc_s), "dac": float(dac), "damp_fs": ctrl._damp_fs, "mu": ctrl.mu,
        "d": ctrl.delay_samples, "fault_at_tick": fault_at_tick, "progress": progress, "substep": substep,
        "block": 500,
    }
    for i, row in enumerate(Ad.tolist()):
        for j, val in enumerate(row):
            P[f"a{i}{j}"] = val
    for i, val in enumerate(Bd[:, 0].tolist()):
        P[f"bf{i}"] = val
    for i in range(4):
        P[f"dr{i}"] = drive[i].tolist()
    (P["f00"], P["f01"], P["f02"]), (P["f10"], P["f11"], P["f12"]) = mats[0].tolist()
    (P["c00"], P["c01"], P["c02"]), (P["c10"], P["c11"], P["c12"]) = mats[1].tolist()
    if sensor_noise is not None:
        P["sn"] = sensor_noise.tolist()
    if act_noise is not None:
        P["an"] = act_noise.tolist()
    for tag, (b, a) in (("f", (fb, fa)), ("c", (cb, ca)), ("m", (mb, ma))):
        for i, val in enumerate(b):
            P[f"{tag}b{i}"] = float(val)
        for i, val in enumerate(a):
            P[f"{tag}a{i}"] = float(val)
    x = [float(val) for val in X0]
    P["x0"], P["x1"], P["x2"], P["x3"] = x
    P["p"], P["v"] = float(p0), 0.0
    return _compiled(key)(P)


def run_single(ctrl, n, Ad, Bd, drive, xu, vu_mid, X0, p0, mats, sub_mats, substeps, ke, be, xw, ku, bu, mu,
               enc_m, enc_s, dac, flim, sensor_noise, act_noise, fault_at_tick, bilateral, record, progress):
    """A batch of one through :func:`run`; the trace signals as (1, n) arrays, like the batch loop's."""
    sub_f, sub_c = sub_mats

    def substep(p, v, u):
        """The reference loop's sub-stepping on the same (3, 1) array and matrix products (so the
        same bits), choosing each sub-step's mode on floats instead of evaluating both modes."""
        Z = np.array([[p], [v], [u]])
        for _ in range(substeps):
            zp, zv = float(Z[0, 0]), float(Z[1, 0])
            Z[:2] = (sub_c if (zp > 0 and ke * zp + be * zv > 0) else sub_f) @ Z
        return float(Z[0, 0]), float(Z[1, 0])

    want = set(record)
    rec = [s for s in TRACE_SIGNALS if s in want and s not in ("hand_force_n", "intended_position_m")]
    if "hand_force_n" in want:
        rec += [s for s in ("handle_position_m", "_vh") if s not in rec]
    got, fault, fault_tick, sat = run(
        ctrl, n=n, Ad=Ad, Bd=Bd, drive=drive, X0=X0, p0=p0, mats=mats, substep=substep, ke=ke, be=be, xw=xw,
        enc_m=enc_m, enc_s=enc_s, dac=dac, flim=flim,
        sensor_noise=None if sensor_noise is None else sensor_noise[:, 0],
        act_noise=None if act_noise is None else act_noise[:, 0],
        fault_at_tick=fault_at_tick, bilateral=bilateral, record=rec, progress=progress)
    arr = {name: np.array(vals, dtype=float) for name, vals in got.items()}
    out = {}
    for name in dict.fromkeys(record):
        if name == "hand_force_n":  # the reference loop's ku (x2 - xu[k]) + bu (x3 - vu[k]), elementwise
            x = ku * (arr["handle_position_m"] - xu) + bu * (arr["_vh"] - vu_mid)
        elif name == "intended_position_m":
            x = mu * xu
        else:
            x = arr[name]
        out[name] = x[None, :]
    return out, fault, fault_tick, sat


def reference_loop(ctrl, n, d, Ad, Bd, drive, xu, vu_mid, X0, p, mats, sub_mats, substeps, ke, be, xw, ku, bu, mu,
                   enc_m, enc_s, dac, flim, sensor_noise, act_noise, fault_at_tick, bilateral, record, progress):
    """The tick loop of :func:`sysid.teleoperation.simulate.simulate` for a batch of one, on Python floats, calling
    :meth:`Controller.step` each tick: the reference that :func:`run` must equal bit for bit."""
    a = Ad.tolist()
    bF = Bd[:, 0].tolist()
    dr = [drive[i].tolist() for i in range(4)]
    x0, x1, x2, x3 = (float(v) for v in X0)
    v = 0.0
    (f00, f01, f02), (f10, f11, f12) = mats[0].tolist()
    (c00, c01, c02), (c10, c11, c12) = mats[1].tolist()
    sn = sensor_noise[:, 0].tolist() if sensor_noise is not None else None
    an = act_noise[:, 0].tolist() if act_noise is not None else None
    fifo_F, fifo_u = [0.0] * d, [0.0] * d
    keep = {name: [] for name in record}
    r_xm, r_xh, r_xs, r_xc, r_fs, r_ff, r_fc, r_hand, r_hat, r_xu = (
        keep.get(nm) for nm in TRACE_SIGNALS)
    step = ctrl.step
    xu_l, vu_l = xu.tolist(), vu_mid.tolist()

    def q(x, res):
        return res * round(x / res) if res > 0 else x

    for k in range(n):
        inc = bilateral or (p > 0 and ke * p + be * v > 0)
        Fc = ke * p + be * v if inc else 0.0
        Fs = Fc + sn[k] if sn is not None else Fc
        if fault_at_tick is not None and k == fault_at_tick:
            Fs = float("nan")
        cmd = step((q(x0, enc_m), q(p + xw, enc_s), Fs))
        if d:
            F_app = fifo_F.pop(0)
            fifo_F.append(cmd.master_force_n)
            u_app = fifo_u.pop(0)
            fifo_u.append(cmd.slave_force_n)
        else:
            F_app, u_app = cmd.master_force_n, cmd.slave_force_n
        F = q(F_app, dac)
        F = flim if F > flim else (-flim if F < -flim else F)
        if an is not None:
            F += an[k]
        if r_xm is not None:
            r_xm.append(x0)
        if r_xh is not None:
            r_xh.append(x2)
        if r_xs is not None:
            r_xs.append(p + xw)
        if r_xc is not None:
            r_xc.append(cmd.slave_command_m)
        if r_fs is not None:
            r_fs.append(Fs)
        if r_ff is not None:
            r_ff.append(F)
        if r_fc is not None:
            r_fc.append(Fc)
        if r_hand is not None:
            r_hand.append(ku * (x2 - xu_l[k]) + bu * (x3 - vu_l[k]))
        if r_hat is not None:
            r_hat.append(cmd.cancel_estimate_m)
        if r_xu is not None:
            r_xu.append(mu * xu_l[k])
        a0, a1, a2, a3 = a
        x0, x1, x2, x3 = (
            a0[0] * x0 + a0[1] * x1 + a0[2] * x2 + a0[3] * x3 + bF[0] * F + dr[0][k],
            a1[0] * x0 + a1[1] * x1 + a1[2] * x2 + a1[3] * x3 + bF[1] * F + dr[1][k],
            a2[0] * x0 + a2[1] * x1 + a2[2] * x2 + a2[3] * x3 + bF[2] * F + dr[2][k],
            a3[0] * x0 + a3[1] * x1 + a3[2] * x2 + a3[3] * x3 + bF[3] * F + dr[3][k],
        )
        if inc:
            p1, v1 = c00 * p + c01 * v + c02 * u_app, c10 * p + c11 * v + c12 * u_app
        else:
            p1, v1 = f00 * p + f01 * v + f02 * u_app, f10 * p + f11 * v + f12 * u_app
        if not bilateral and (p1 > 0 and ke * p1 + be * v1 > 0) != inc:
            Z = np.array([[p], [v], [u_app]])
            for _ in range(substeps):
                Z[:2] = advance_slave(Z, wall_contact(Z[0], Z[1], ke, be), sub_mats)
            p1, v1 = float(Z[0, 0]), float(Z[1, 0])
        p, v = p1, v1
        if progress is not None and (k + 1) % 500 == 0:
            progress(500)
    out = {name: np.asarray(vals, dtype=float)[None, :] for name, vals in keep.items()}
    return out, p, v

