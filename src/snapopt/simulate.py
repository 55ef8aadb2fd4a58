"""Forward simulation of a trajectory in MuJoCo: does it stand up on a real foot?

The robot of the file's model table (snapopt/mjcf.py) stands on a box sole (mass
``FOOT_MASS_FRACTION`` of the robot, from -heel to toe, bottom face on the floor at O's
height) with planar dofs (slide x, slide z, pitch about y) and real sole-floor contact
(friction 1). The joints track the playback (snapopt/playback.py) with a computed-torque
law (inverse-dynamics feed-forward and PD) run at ``CONTROL_HZ``, its output held in
between, the classical controller for a trajectory that comes with its own accelerations:

    tau = ID_fixed(q, q', q''_ref) + I_j (KP (q_ref - q) + KD (q'_ref - q'))

where ID_fixed is MuJoCo's inverse dynamics of the model with the sole held fixed, at the
measured joint state, I_j each joint's diagonal inertia at the start, and KP = w^2,
KD = 2 w, w = 2 pi 10 Hz. As long as the foot stays flat this makes the joints follow
the plan, and the floor must then carry the planned wrench:
the measured centre of pressure equals the planned ZMP (moved by the sole's own weight,
which the plan does not have). Where the plan's ZMP leaves the foot, no contact force can
supply that wrench and the sole tips about its heel or toe.

MuJoCo scales a contact's stiffness by the effective mass it sees, here the light sole's:
the stiff contact of snapopt/mjcf.py (0.5 ms time constant) and the 25 us step keep the
sole flat under the ankle servo (at 20 ms and 0.25 ms it rocked and hopped).

Measured: the sole's tilt (pitch) and slip (horizontal displacement), the centre of
pressure from the contact forces, and a fall (tilt over ``FALL_TILT_DEG`` or the CM below
``FALL_CM_FRACTION`` of its planned height).
"""
from __future__ import annotations

import math

import numpy as np

FOOT_MASS_FRACTION = 0.01
GAIN_HZ = 10.0
TIMESTEP = 2.5e-5          # s
CONTROL_HZ = 1000.0
SETTLE_S = 0.3             # s
PIN_ARMATURE = 1e6         # kg m^2 (kg on the slide)
TILT_TOL_DEG = 1.0
SLIP_TOL = 1e-3            # m
COP_TOL = 5e-3             # m
FALL_TILT_DEG = 10.0
FALL_CM_FRACTION = 0.8
CONTACT_MIN_FRACTION = 0.05    # of the robot's weight: below, the sole counts as unloaded
COP_WINDOW_S = 0.005


def simulate(tr, rate: float, kind: str = "snapopt"):
    """(checks, info, series) of the forward simulation of Trajectory ``tr`` played back with ``kind``."""
    from . import mjcf
    from .playback import playback
    from .replay import Multibody, _check

    model, g = tr.model, tr.gravity
    total = float(sum(pm.mass for pm in model.masses))
    foot_mass = FOOT_MASS_FRACTION * total
    mj, m = mjcf.load(model, g, foot_mass=foot_mass, timestep=TIMESTEP)
    m.opt.timestep = TIMESTEP
    d = mj.MjData(m)
    idm = Multibody(model, g)       # the fixed-sole model: controller and plan
    qadr = np.array([m.joint(j).qposadr[0] for j in model.joints])
    vadr = np.array([m.joint(j).dofadr[0] for j in model.joints])
    base = [m.joint(b).qposadr[0] for b in mjcf.BASE_JOINTS]
    vbase = [m.joint(b).dofadr[0] for b in mjcf.BASE_JOINTS]
    act = np.array([m.actuator(j).id for j in model.joints])
    sole = m.geom("sole").id
    mass_ids = [m.body("mass:" + pm.name).id for pm in model.masses]
    w = np.array([pm.mass for pm in model.masses])

    s = playback(tr.t, tr.q, kind)
    T = float(tr.t[-1])
    wn = 2 * math.pi * GAIN_HZ
    kp, kd = wn**2, 2 * wn
    # PD gains scaled by each joint's own inertia (the fixed-sole mass matrix at the start);
    # the D part is MuJoCo's velocity actuator, which implicitfast integrates implicitly: an
    # explicit damping torque between the heavy robot and the light sole would need a
    # sub-microsecond time step
    idm._state(s(0.0))
    idm.mj.mj_forward(idm.m, idm.d)
    full = np.zeros((idm.m.nv, idm.m.nv))
    idm.mj.mj_fullM(idm.m, idm.d, full)
    inertia = np.diag(full)[idm.vadr]
    servo = np.array([m.actuator("rate:" + j).id for j in model.joints])
    kv = kd * inertia
    m.actuator_gainprm[servo, 0] = kv
    m.actuator_biasprm[servo, 2] = -kv

    def control(qr, qdr, qar):
        q, qd = d.qpos[qadr].copy(), d.qvel[vadr].copy()
        idm.wrench(q, qd, qar)
        d.ctrl[act] = idm.d.qfrc_inverse[idm.vadr] + inertia * kp * (qr - q)
        d.ctrl[servo] = qdr

    # start with the sole loaded: the robot held in its first posture sinks into the floor
    # (sole x and pitch pinned by a huge armature) for SETTLE_S, then starts from the plan's
    # first posture and rates at the settled depth
    per_control = max(1, int(round(1.0 / (CONTROL_HZ * TIMESTEP))))
    d.qpos[qadr] = s(0.0)
    mj.mj_forward(m, d)
    pinned = [vbase[0], vbase[2]]
    m.dof_armature[pinned] = PIN_ARMATURE
    zero = np.zeros(len(qadr))
    for i in range(int(round(SETTLE_S / TIMESTEP))):
        if i % per_control == 0:
            control(tr.q[0], zero, zero)
        mj.mj_step(m, d)
    m.dof_armature[pinned] = 0.0
    settled = d.qpos[base].copy()
    mj.mj_resetData(m, d)
    d.qpos[base] = settled
    d.qpos[qadr] = s(0.0)
    d.qvel[vadr] = s(0.0, 1)
    mj.mj_forward(m, d)
    steps = int(round(T / TIMESTEP))
    every = max(1, int(round(1.0 / (rate * TIMESTEP))))
    rec = {k: [] for k in ("t", "tilt", "slip", "lift", "moment", "fz", "cm_z", "track", "links")}
    force = np.zeros(6)
    fell_at = None

    def sole_load():
        """(F_z, x-moment sum F_z x) of the sole-floor contact forces now, N and N m."""
        out = np.zeros(2)
        for c in range(d.ncon):
            con = d.contact[c]
            if sole in (con.geom1, con.geom2):
                mj.mj_contactForce(m, d, c, force)
                fz = abs((con.frame.reshape(3, 3).T @ force[:3])[2])   # frame rows are the axes
                out += (fz, fz * con.pos[0])
        return out

    acc, n_acc = np.zeros(2), 0
    for i in range(steps + 1):
        t = d.time
        if i % every == 0 or i == steps:
            fz_tot, mom = (acc / max(n_acc, 1)) if n_acc else sole_load()   # mean since the last record
            acc, n_acc = np.zeros(2), 0
            xs = d.xpos[mass_ids]
            rec["t"].append(t)
            rec["tilt"].append(math.degrees(d.qpos[base[2]] - settled[2]))
            rec["slip"].append(d.qpos[base[0]] - settled[0])
            rec["lift"].append(d.qpos[base[1]] - settled[1])
            rec["fz"].append(fz_tot)
            rec["moment"].append(mom)
            rec["cm_z"].append(float(w @ xs[:, 2] / w.sum()))
            rec["track"].append(float(np.max(np.abs(d.qpos[qadr] - s(min(t, T))))))
            rec["links"].append(_links(m, d, model))
            if fell_at is None and (abs(rec["tilt"][-1]) > FALL_TILT_DEG):
                fell_at = t
        if i == steps:
            break
        if i % per_control == 0:     # the controller runs at CONTROL_HZ, its output held
            tc = min(t, T)
            control(s(tc), s(tc, 1), s(tc, 2))
        mj.mj_step(m, d)
        acc += sole_load()
        n_acc += 1
        if not np.all(np.isfinite(d.qpos)):
            fell_at = t if fell_at is None else fell_at
            break
    ts = np.array(rec["t"])
    # the plan on the same times: the fixed-sole wrench of the playback, plus the sole's weight
    # at its centre (the plan has no foot), gives the planned centre of pressure on the floor
    xf = (model.toe - model.heel) / 2
    plan_zmp, plan_cop, plan_cm = [], [], []
    for tt in ts:
        fx, fz, my = idm.wrench(s(tt), s(tt, 1), s(tt, 2))
        plan_zmp.append(-my / fz if fz > 0 else math.nan)
        plan_cop.append((-my + foot_mass * g * xf) / (fz + foot_mass * g))
        idm.mj.mj_kinematics(idm.m, idm.d)
        plan_cm.append(float(w @ idm.d.xpos[[idm.m.body("mass:" + pm.name).id for pm in model.masses], 2] / w.sum()))
    plan_zmp, plan_cop, plan_cm = map(np.array, (plan_zmp, plan_cop, plan_cm))
    cm_z = np.array(rec["cm_z"])
    low = np.flatnonzero(cm_z < FALL_CM_FRACTION * plan_cm)
    if low.size and (fell_at is None or ts[low[0]] < fell_at):
        fell_at = float(ts[low[0]])
    # the centre of pressure as a force plate reports it: force and moment averaged over every
    # solver step, then over COP_WINDOW_S (single steps put the whole load on one corner pair
    # now and then)
    win = max(1, int(round(COP_WINDOW_S * rate)))
    kernel = np.ones(win) / win
    fz_f = np.convolve(rec["fz"], kernel, mode="same")
    mom_f = np.convolve(rec["moment"], kernel, mode="same")
    loaded = fz_f > CONTACT_MIN_FRACTION * total * g
    cop = np.where(loaded, mom_f / np.where(loaded, fz_f, 1.0), math.nan)
    inner = (ts >= tr.t[1] - 1e-12) & (ts <= tr.t[-2] + 1e-12)
    err = np.abs(cop - plan_cop)
    err_in = np.where(inner, np.where(np.isfinite(err), err, math.inf), 0.0)   # unloaded sole: infinite
    k = int(np.argmax(err_in))
    tilt, slip, lift = (np.abs(np.array(rec[n])) for n in ("tilt", "slip", "lift"))
    kt, ks = int(np.argmax(tilt)), int(np.argmax(slip))
    fell = fell_at is not None
    checks = [
        _check("sim_tilt", float(tilt[kt]), TILT_TOL_DEG, "deg", "largest tilt of the stance sole (simulation)",
               t_s=float(ts[kt])),
        _check("sim_slip", float(slip[ks]), SLIP_TOL, "m", "largest horizontal slip of the stance sole (simulation)",
               t_s=float(ts[ks])),
        _check("sim_cop", float(err_in[k]), COP_TOL, "m",
               "largest distance measured - planned centre of pressure (simulation, t_1..t_K-1; infinite where the sole is unloaded)",
               t_s=float(ts[k])),
        _check("sim_fall", 1.0 if fell else 0.0, 0.0, "1", "the robot fell (1) or not (0) (simulation)",
               **({"t_s": float(fell_at)} if fell else {})),
    ]
    raw = np.where(inner & np.isfinite(cop), np.abs(cop - plan_zmp), 0.0)
    why = []
    if tilt[kt] > TILT_TOL_DEG:
        why.append(f"the sole tips {tilt[kt]:.3g} deg (at t = {ts[kt]:.3f} s; the {'toe' if rec['tilt'][kt] > 0 else 'heel'} "
                   "stays down)")
    if err_in[k] > COP_TOL:
        zk = plan_zmp[k]
        beyond = (f"; the plan's ZMP there is {(zk - model.toe) * 1000:.3g} mm beyond the toe" if zk > model.toe else
                  f"; the plan's ZMP there is {(-model.heel - zk) * 1000:.3g} mm beyond the heel" if zk < -model.heel
                  else "")
        why.append(f"the centre of pressure is {err_in[k] * 1000:.3g} mm from the plan at t = {ts[k]:.3f} s{beyond}")
    if fell:
        why.append(f"the robot falls at t = {fell_at:.3f} s")
    summary = (f"sole tilt up to {tilt[kt]:.3g} deg, slip {slip[ks] * 1000:.3g} mm, lift {np.max(lift) * 1000:.3g} mm, "
               f"|CoP - planned| up to {err_in[k] * 1000:.3g} mm, joint tracking error up to "
               f"{math.degrees(max(rec['track'])):.3g} deg; " + ("; ".join(why) if why else "the robot stands"))
    info = {"summary": summary, "playback": kind, "foot_mass_kg": foot_mass, "timestep_s": TIMESTEP, "gain_hz": GAIN_HZ,
            "controller": "inverse-dynamics feed-forward (fixed sole) + PD scaled by each joint's inertia, KP = w^2, KD = 2w",
            "fell": fell, "fall_time_s": fell_at, "max_abs_cop_minus_file_zmp_m": float(np.max(raw)),
            "max_tracking_error_deg": math.degrees(max(rec["track"])), "max_lift_m": float(np.max(lift))}
    series = {"t": ts, "cop": cop, "plan_cop": plan_cop, "plan_zmp": plan_zmp, "tilt": np.array(rec["tilt"]),
              "links_sim": rec["links"], "links_plan": [_plan_links(idm, s(tt), model) for tt in ts],
              "heel": -model.heel, "toe": model.toe, "sole_pose": np.array([rec["slip"], rec["lift"], rec["tilt"]]).T}
    return checks, info, series


def _links(m, d, model):
    """Each link's end points (x, z) [L, 2, 2] from the simulation (sites prox:/dist:)."""
    return np.array([[d.site_xpos[m.site("prox:" + l.name).id][[0, 2]],
                      d.site_xpos[m.site("dist:" + l.name).id][[0, 2]]] for l in model.links])


def _plan_links(idm, q, model):
    idm._state(q)
    idm.mj.mj_kinematics(idm.m, idm.d)
    return _links(idm.m, idm.d, model)
