/* Robot transmission of seed section 2.2.1: FMI 2.0 co-simulation FMU.
 *
 * Seven brushless motors on four carriages; see ../README.md for the axes, every parameter, its
 * unit and its source. Each motor: ideal current amplifier (saturated at current_limit_a),
 * torque constant, rotor inertia plus the load reflected through the planetary gearhead and a
 * lead screw (translation) or a square shaft with spur gears (rotation), viscous and Coulomb
 * friction, a quadrature encoder on the motor shaft. A discrete PID position loop per motor at
 * pid_rate_hz (seed: Teensy, 1 kHz) holds its current command for one PID period; the mechanics
 * are sub-stepped substeps_per_pid times per period, each sub-step solved exactly for the
 * constant torque (linear first-order speed dynamics), so switches, home sensors and stiction
 * resolve to one sub-step.
 *
 * Homing (seed 2.2.1) starts with the first doStep: each carriage retracts until its
 * photointerruptor trips (true position <= 0), latches the encoder there as home and holds it;
 * then its rotation advances until the reflective mark is seen (true angle >= 0), latches and
 * holds. Setpoints are ignored until every axis is homed. The end-of-travel switches cut the
 * translation current that drives further into that end (the carriage coasts to rest on its
 * friction and can be driven back out). The host link counts as lost when host_heartbeat has not
 * changed for longer than link_timeout_s: every axis then holds the setpoint it had, until the
 * heartbeat changes again.
 *
 * Value references: one double array indexed by value reference (VR_* below, mirrored by
 * modelDescription.xml). doStep allocates nothing.
 */
#include <math.h>
#include <stddef.h>
#include <stdio.h>
#include <string.h>

#include "fmi2_common.h"

#define GUID "{7d1f4a9e-3c2b-4e6f-9a8d-5b0c1e2f3a47}"
#define TWO_PI 6.283185307179586
#define N_AXES 7

enum {
    VR_SETPOINT = 0, /* + axis: inputs */
    VR_HEARTBEAT = 7,
    VR_POS = 10, /* + axis: outputs */
    VR_ENC = 20,
    VR_CURRENT = 30,
    VR_SOFT = 40,
    VR_SWITCH = 50, /* translation axes only */
    VR_AXIS_HOMED = 60,
    VR_HOMED = 70,
    VR_HOLDING = 71,
    VR_KT = 100, /* parameters shared by all motors */
    VR_JM,
    VR_BM,
    VR_FC,
    VR_IMAX,
    VR_GEAR,
    VR_CPR,
    VR_LEAD,
    VR_SPUR,
    VR_MASS,
    VR_JTOOL,
    VR_KP,
    VR_KI,
    VR_KD,
    VR_PID_HZ,
    VR_SUBSTEPS,
    VR_HOME_V,
    VR_HOME_W,
    VR_SETTLE,
    VR_LINK_TIMEOUT,
    VR_ILIM,
    VR_VMAX,
    VR_WMAX,
    VR_LAST_GLOBAL = VR_WMAX,
    VR_AXIS_PARAM = 200, /* + 10 * axis + P_* */
    N_VR = 270
};
enum { P_START = 0, P_SOFT_MIN, P_SOFT_MAX, P_HARD_MIN, P_HARD_MAX };
enum { K_NONE = 0, K_INPUT, K_OUTPUT, K_PARAM };

/* Axis order: sheath, aiming (insertion, roll), tendon (insertion, roll), needle (ins., roll). */
static const int IS_ROT[N_AXES] = {0, 0, 1, 0, 1, 0, 1};
/* The translation axis of the same carriage: a rotation homes after it. */
static const int PARTNER[N_AXES] = {-1, -1, 1, -1, 3, -1, 5};
static const char *const AXIS_NAME[N_AXES] = {
    "sheath_insertion", "aiming_insertion", "aiming_roll", "tendon_insertion",
    "tendon_roll",      "needle_insertion", "needle_roll"};

typedef enum { H_WAIT, H_SEEK, H_SETTLE, H_DONE } Homing;

typedef struct {
    double scale;   /* load units (mm or rad) per motor rad */
    double inertia; /* total at the motor shaft, kg m^2 */
    double a;       /* viscous friction / inertia, 1/s */
    double decay;   /* exp(-a h) over one sub-step */
    double theta;   /* true motor angle since power-up, rad */
    double omega;   /* motor speed, rad/s */
    double integ;   /* PID integrator, A */
    double y_prev;  /* encoder angle at the previous PID tick, rad */
    double i_cmd;   /* PID current command, A */
    double i_applied;
    double ref;      /* PID target, motor rad in the power-up frame */
    double home;     /* encoder angle latched at home, motor rad; 0 before homing */
    double setpoint; /* clamped setpoint in use, load units */
    double ref_load; /* slew-limited reference after homing, load units */
    double held;     /* setpoint held while the link is lost */
    double settle_left;
    Homing phase;
    int soft_flag;
} Axis;

typedef struct {
    FmuBase base; /* first: see fmi2_common.h */
    double r[N_VR];
    Axis ax[N_AXES];
    double h_sub, t_pid;
    long long n_sub, n_per_pid, hb_tick;
    double last_hb;
    int holding, homed;
} Transmission;

static int vr_kind(fmi2ValueReference vr) {
    if (vr < VR_HEARTBEAT + 1) return K_INPUT;
    if (vr >= VR_POS && vr < VR_HOLDING + 1) {
        int off = (int)vr % 10;
        if (vr >= VR_HOMED) return K_OUTPUT;
        if (off >= N_AXES) return K_NONE;
        if (vr >= VR_SWITCH && vr < VR_SWITCH + N_AXES && IS_ROT[off]) return K_NONE;
        return K_OUTPUT;
    }
    if (vr >= VR_KT && vr <= VR_LAST_GLOBAL) return K_PARAM;
    if (vr >= VR_AXIS_PARAM && vr < N_VR) {
        int axis = (int)(vr - VR_AXIS_PARAM) / 10, p = (int)(vr - VR_AXIS_PARAM) % 10;
        if (p <= P_SOFT_MAX) return K_PARAM;
        if (p <= P_HARD_MAX && !IS_ROT[axis]) return K_PARAM;
    }
    return K_NONE;
}

#define FAIL(n, ...) fmu_fail(&(n)->base, __VA_ARGS__)

static double axis_param(const Transmission *n, int axis, int p) {
    return n->r[VR_AXIS_PARAM + 10 * axis + p];
}

static void set_defaults(Transmission *n) {
    static const double global_defaults[VR_LAST_GLOBAL - VR_KT + 1] = {
        0.0136, 4.5e-7, 2e-7, 3e-4, 1.0,  19.0, 2048.0, 2.0, 2.0,  0.2,
        2e-6,   0.64,   17.0, 0.008, 1000.0, 10.0, 10.0, TWO_PI, 0.2, 0.1, 10.0, 20.0, 3.0 * TWO_PI};
    static const double rot_soft[N_AXES] = {0, 0, TWO_PI, 0, TWO_PI, 0, 1000.0};
    int a;
    memset(n->r, 0, sizeof n->r);
    memcpy(n->r + VR_KT, global_defaults, sizeof global_defaults);
    for (a = 0; a < N_AXES; a++) {
        double *p = n->r + VR_AXIS_PARAM + 10 * a;
        if (IS_ROT[a]) {
            p[P_START] = 1.0;
            p[P_SOFT_MIN] = -rot_soft[a];
            p[P_SOFT_MAX] = rot_soft[a];
        } else {
            p[P_START] = 3.0;
            p[P_SOFT_MIN] = 0.0;
            p[P_SOFT_MAX] = 120.0;
            p[P_HARD_MIN] = -2.0;
            p[P_HARD_MAX] = 125.0;
        }
    }
    n->base.time = n->base.start_time = 0.0;
}

/* True load-side position relative to home (mm, or rad from the mark). */
static double load_position(const Transmission *n, int a) {
    const Axis *x = &n->ax[a];
    double start = axis_param(n, a, P_START);
    return (IS_ROT[a] ? -start : start) + x->theta * x->scale;
}

static double encoder_angle(const Transmission *n, const Axis *x) {
    double per_count = TWO_PI / n->r[VR_CPR];
    return floor(x->theta / per_count) * per_count;
}

static int at_switch(const Transmission *n, int a, double pos) {
    return !IS_ROT[a] &&
           (pos >= axis_param(n, a, P_HARD_MAX) || pos <= axis_param(n, a, P_HARD_MIN));
}

static void init_state(Transmission *n) {
    const double *r = n->r;
    int a;
    n->n_per_pid = (long long)llround(r[VR_SUBSTEPS]);
    if (n->n_per_pid < 1) n->n_per_pid = 1;
    n->t_pid = 1.0 / r[VR_PID_HZ];
    n->h_sub = n->t_pid / (double)n->n_per_pid;
    for (a = 0; a < N_AXES; a++) {
        Axis *x = &n->ax[a];
        double gear = r[VR_GEAR], reflected;
        memset(x, 0, sizeof *x);
        if (IS_ROT[a]) {
            x->scale = 1.0 / (gear * r[VR_SPUR]);
            reflected = r[VR_JTOOL] * x->scale * x->scale;
        } else {
            double lead_m_per_rad = r[VR_LEAD] * 1e-3 / TWO_PI;
            x->scale = r[VR_LEAD] / (TWO_PI * gear);
            reflected = r[VR_MASS] * (lead_m_per_rad / gear) * (lead_m_per_rad / gear);
        }
        x->inertia = r[VR_JM] + reflected;
        x->a = r[VR_BM] / x->inertia;
        x->decay = exp(-x->a * n->h_sub);
        x->phase = IS_ROT[a] ? H_WAIT : H_SEEK;
        x->settle_left = r[VR_SETTLE];
    }
    n->n_sub = 0;
    n->hb_tick = 0;
    n->last_hb = r[VR_HEARTBEAT];
    n->holding = 0;
    n->homed = 0;
}

static void write_outputs(Transmission *n) {
    double *r = n->r;
    int a, homed = 1;
    for (a = 0; a < N_AXES; a++) {
        const Axis *x = &n->ax[a];
        double pos = load_position(n, a);
        r[VR_POS + a] = pos;
        r[VR_ENC + a] = (encoder_angle(n, x) - x->home) * x->scale;
        r[VR_CURRENT + a] = x->i_applied;
        r[VR_SOFT + a] = x->soft_flag ? 1.0 : 0.0;
        if (!IS_ROT[a]) r[VR_SWITCH + a] = at_switch(n, a, pos) ? 1.0 : 0.0;
        r[VR_AXIS_HOMED + a] = x->phase == H_DONE ? 1.0 : 0.0;
        homed = homed && x->phase == H_DONE;
    }
    r[VR_HOMED] = homed ? 1.0 : 0.0;
    r[VR_HOLDING] = n->holding ? 1.0 : 0.0;
}

static double clamp(double v, double lo, double hi) { return v < lo ? lo : (v > hi ? hi : v); }

static void pid_tick(Transmission *n) {
    const double *r = n->r;
    double imax = r[VR_IMAX], T = n->t_pid;
    long long tick = n->n_sub / n->n_per_pid;
    int a, homed = 1;

    if (r[VR_HEARTBEAT] != n->last_hb) {
        n->last_hb = r[VR_HEARTBEAT];
        n->hb_tick = tick;
        n->holding = 0;
    } else if (r[VR_LINK_TIMEOUT] > 0.0 && !n->holding &&
               (double)(tick - n->hb_tick) * T > r[VR_LINK_TIMEOUT] + 0.5 * T) {
        n->holding = 1;
        for (a = 0; a < N_AXES; a++) n->ax[a].held = n->ax[a].setpoint;
    }

    for (a = 0; a < N_AXES; a++) {
        Axis *x = &n->ax[a];
        if (x->phase == H_WAIT && n->ax[PARTNER[a]].phase == H_DONE) x->phase = H_SEEK;
        if (x->phase == H_SETTLE) {
            x->settle_left -= T;
            if (x->settle_left <= 0.5 * T) x->phase = H_DONE;
        }
        homed = homed && x->phase == H_DONE;
    }
    n->homed = homed;

    for (a = 0; a < N_AXES; a++) {
        Axis *x = &n->ax[a];
        double y, e, p, d, u, integ;
        x->soft_flag = 0;
        if (x->phase == H_SEEK) {
            double speed = IS_ROT[a] ? r[VR_HOME_W] : -r[VR_HOME_V];
            x->ref += speed / x->scale * T;
        } else if (x->phase == H_DONE && homed) {
            double sp = n->holding ? x->held : r[VR_SETPOINT + a];
            double lo = axis_param(n, a, P_SOFT_MIN), hi = axis_param(n, a, P_SOFT_MAX);
            double clamped = clamp(sp, lo, hi);
            double slew = (IS_ROT[a] ? r[VR_WMAX] : r[VR_VMAX]) * T;
            x->soft_flag = clamped != sp;
            x->setpoint = clamped;
            x->ref_load += clamp(clamped - x->ref_load, -slew, slew);
            x->ref = x->home + x->ref_load / x->scale;
        }
        y = encoder_angle(n, x);
        e = x->ref - y;
        p = r[VR_KP] * e;
        d = -r[VR_KD] * (y - x->y_prev) / T;
        x->y_prev = y;
        integ = x->integ + r[VR_KI] * T * e;
        u = p + integ + d;
        /* Conditional integration: no integrating further into a saturated command. */
        if (!((u > imax && e > 0.0) || (u < -imax && e < 0.0)))
            x->integ = clamp(integ, -r[VR_ILIM], r[VR_ILIM]);
        x->i_cmd = clamp(p + x->integ + d, -imax, imax);
    }
}

/* Advance one motor over h with the drive torque held: exact for viscous friction, Coulomb
 * friction with stiction (the shaft stops at zero speed inside the sub-step). */
static void integrate(Axis *x, double tau_drive, double fc, double b, double h) {
    double w0 = x->omega, tau, w1, dth, winf = 0.0, acc = 0.0;
    if (w0 == 0.0) {
        if (fabs(tau_drive) <= fc) return;
        tau = tau_drive - copysign(fc, tau_drive);
    } else {
        tau = tau_drive - copysign(fc, w0);
    }
    if (x->a > 0.0) {
        winf = tau / b;
        w1 = winf + (w0 - winf) * x->decay;
        dth = winf * h + (w0 - winf) * (1.0 - x->decay) / x->a;
    } else {
        acc = tau / x->inertia;
        w1 = w0 + acc * h;
        dth = w0 * h + 0.5 * acc * h * h;
    }
    if (fc > 0.0 && w0 != 0.0 && (w1 > 0.0) != (w0 > 0.0)) {
        double t0;
        if (x->a > 0.0) {
            t0 = -log(-winf / (w0 - winf)) / x->a;
            dth = winf * t0 + (w0 - winf) * (1.0 - exp(-x->a * t0)) / x->a;
        } else {
            t0 = -w0 / acc;
            dth = w0 * t0 + 0.5 * acc * t0 * t0;
        }
        w1 = 0.0;
    }
    x->theta += dth;
    x->omega = w1;
}

static void substep(Transmission *n) {
    const double *r = n->r;
    int a;
    for (a = 0; a < N_AXES; a++) {
        Axis *x = &n->ax[a];
        double i = x->i_cmd, pos;
        if (!IS_ROT[a]) {
            pos = load_position(n, a);
            if (pos >= axis_param(n, a, P_HARD_MAX) && i > 0.0) i = 0.0;
            if (pos <= axis_param(n, a, P_HARD_MIN) && i < 0.0) i = 0.0;
        }
        x->i_applied = i;
        integrate(x, r[VR_KT] * i, r[VR_FC], r[VR_BM], n->h_sub);
        if (x->phase == H_SEEK) {
            pos = load_position(n, a);
            if (IS_ROT[a] ? pos >= 0.0 : pos <= 0.0) {
                x->home = encoder_angle(n, x);
                x->ref = x->home;
                x->phase = H_SETTLE;
            }
        }
    }
}

static fmi2Status check_parameters(Transmission *n) {
    static const struct {
        int vr;
        const char *name;
        int strict; /* 1: > 0, 0: >= 0 */
    } positive[] = {
        {VR_KT, "motor_torque_constant_nm_per_a", 1}, {VR_JM, "motor_inertia_kg_m2", 1},
        {VR_BM, "motor_viscous_friction_nm_s_per_rad", 0}, {VR_FC, "coulomb_friction_nm", 0},
        {VR_IMAX, "current_limit_a", 1}, {VR_GEAR, "gear_ratio", 1},
        {VR_CPR, "encoder_counts_per_rev", 1}, {VR_LEAD, "lead_mm_per_rev", 1},
        {VR_SPUR, "spur_gear_ratio", 1}, {VR_MASS, "carriage_mass_kg", 0},
        {VR_JTOOL, "tool_inertia_kg_m2", 0}, {VR_KP, "pid_kp_a_per_rad", 0},
        {VR_KI, "pid_ki_a_per_rad_s", 0}, {VR_KD, "pid_kd_a_s_per_rad", 0},
        {VR_PID_HZ, "pid_rate_hz", 1}, {VR_SUBSTEPS, "substeps_per_pid", 1},
        {VR_HOME_V, "homing_speed_mm_per_s", 1}, {VR_HOME_W, "homing_speed_rad_per_s", 1},
        {VR_SETTLE, "homing_settle_s", 0}, {VR_LINK_TIMEOUT, "link_timeout_s", 0},
        {VR_ILIM, "pid_integrator_limit_a", 1}, {VR_VMAX, "max_speed_mm_per_s", 1},
        {VR_WMAX, "max_speed_rad_per_s", 1},
    };
    const double *r = n->r;
    size_t k;
    int a;
    for (k = 0; k < sizeof positive / sizeof positive[0]; k++) {
        double v = r[positive[k].vr];
        if (positive[k].strict ? !(v > 0.0 && isfinite(v)) : !(v >= 0.0 && isfinite(v)))
            return FAIL(n, "%s: expected %s, got %g", positive[k].name,
                        positive[k].strict ? "> 0" : ">= 0", v);
    }
    if (r[VR_SUBSTEPS] != floor(r[VR_SUBSTEPS]) || r[VR_CPR] != floor(r[VR_CPR]))
        return FAIL(n, "substeps_per_pid and encoder_counts_per_rev: expected integers, got %g, %g",
                    r[VR_SUBSTEPS], r[VR_CPR]);
    for (a = 0; a < N_AXES; a++) {
        double start = axis_param(n, a, P_START);
        double smin = axis_param(n, a, P_SOFT_MIN), smax = axis_param(n, a, P_SOFT_MAX);
        if (!(smin <= smax))
            return FAIL(n, "soft_min_%s, soft_max_%s: expected min <= max, got %g, %g",
                        AXIS_NAME[a], AXIS_NAME[a], smin, smax);
        if (IS_ROT[a]) {
            if (!(start >= 0.0 && start < TWO_PI))
                return FAIL(n, "start_offset_%s: expected 0 <= angle < 2 pi rad, got %g",
                            AXIS_NAME[a], start);
        } else {
            double hmin = axis_param(n, a, P_HARD_MIN), hmax = axis_param(n, a, P_HARD_MAX);
            if (!(hmin < 0.0 && hmax > 0.0))
                return FAIL(n, "hard_min_%s, hard_max_%s: expected min < 0 < max (home is 0), "
                            "got %g, %g", AXIS_NAME[a], AXIS_NAME[a], hmin, hmax);
            if (!(start >= 0.0 && start < hmax))
                return FAIL(n, "start_offset_%s: expected 0 <= offset < hard_max_%s = %g mm, "
                            "got %g", AXIS_NAME[a], AXIS_NAME[a], hmax, start);
        }
    }
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Transmission *n = (Transmission *)c;
    if (n->base.mode != FMU_INIT) return FAIL(n, "exitInitializationMode: wrong state");
    if (check_parameters(n) != fmi2OK) return fmi2Error;
    init_state(n);
    write_outputs(n);
    n->base.mode = FMU_STEP;
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    Transmission *n = (Transmission *)c;
    size_t i;
    if (fmu_configuring(&n->base)) {
        init_state(n);
        write_outputs(n);
    }
    for (i = 0; i < nvr; i++) {
        if (vr[i] >= N_VR || vr_kind(vr[i]) == K_NONE)
            return FAIL(n, "getReal: unknown value reference %u", (unsigned)vr[i]);
        value[i] = n->r[vr[i]];
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    (void)vr;
    (void)value;
    return fmu_no_variables(c, nvr, "getInteger: no Integer variables");
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    Transmission *n = (Transmission *)c;
    int configuring = fmu_configuring(&n->base);
    size_t i;
    for (i = 0; i < nvr; i++) {
        fmi2ValueReference r = vr[i];
        int kind = r < N_VR ? vr_kind(r) : K_NONE;
        if (kind != K_INPUT && kind != K_PARAM)
            return FAIL(n, "setReal: not an input or parameter: value reference %u", (unsigned)r);
        if (kind == K_PARAM && !configuring)
            return FAIL(n, "setReal: fixed parameter after initialization, value reference %u",
                        (unsigned)r);
        n->r[r] = value[i];
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    (void)vr;
    (void)value;
    return fmu_no_variables(c, nvr, "setInteger: no Integer variables");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    Transmission *n = (Transmission *)c;
    long long target;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (n->base.mode != FMU_STEP) return FAIL(n, "doStep: not initialized");
    if (!(communicationStepSize > 0.0))
        return FAIL(n, "doStep: expected a step size > 0, got %g", communicationStepSize);
    /* Sub-steps sit on an exact grid from the start time; a communication point between two
     * grid points rounds to the nearer one. */
    target = llround((currentCommunicationPoint + communicationStepSize - n->base.start_time) /
                     n->h_sub);
    while (n->n_sub < target) {
        if (n->n_sub % n->n_per_pid == 0) pid_tick(n);
        substep(n);
        n->n_sub++;
    }
    write_outputs(n);
    n->base.time = currentCommunicationPoint + communicationStepSize;
    return fmi2OK;
}

static void reset(FmuBase *base) { set_defaults((Transmission *)base); }

/* A state about to be set: the counts it divides by, its enums, its numbers (fmi2_common.h). */
static int check_state(const FmuBase *base, char *why, size_t size) {
    const Transmission *n = (const Transmission *)base;
    int a;
    if (n->n_per_pid < 1 || n->n_sub < 0 || n->hb_tick < 0) {
        snprintf(why, size, "expected n_per_pid >= 1, n_sub >= 0, hb_tick >= 0; got %lld, %lld, "
                 "%lld", n->n_per_pid, n->n_sub, n->hb_tick);
        return 1;
    }
    if ((n->holding != 0 && n->holding != 1) || (n->homed != 0 && n->homed != 1)) {
        snprintf(why, size, "expected holding and homed of 0 or 1, got %d, %d", n->holding,
                 n->homed);
        return 1;
    }
    if (!fmu_finite(n->r, N_VR, "r", why, size) ||
        !fmu_finite(&n->h_sub, 1, "h_sub", why, size) ||
        !fmu_finite(&n->t_pid, 1, "t_pid", why, size) ||
        !fmu_finite(&n->last_hb, 1, "last_hb", why, size))
        return 1;
    if (!(n->h_sub > 0.0 && n->t_pid > 0.0)) {
        snprintf(why, size, "expected h_sub and t_pid > 0, got %g, %g", n->h_sub, n->t_pid);
        return 1;
    }
    for (a = 0; a < N_AXES; a++) {
        const Axis *x = &n->ax[a];
        int phase;
        memcpy(&phase, &x->phase, sizeof phase);
        if (phase < (int)H_WAIT || phase > (int)H_DONE || (x->soft_flag != 0 && x->soft_flag != 1)) {
            snprintf(why, size, "%s: expected a homing phase of 0 to 3 and a soft flag of 0 or 1, "
                     "got %d, %d", AXIS_NAME[a], phase, x->soft_flag);
            return 1;
        }
        /* the Axis doubles: scale ... settle_left, contiguous from its start */
        if (!fmu_finite(&x->scale, offsetof(Axis, phase) / sizeof(double), AXIS_NAME[a], why,
                        size))
            return 1;
    }
    return 0;
}

const FmuModel FMU_MODEL = {
    .name = "transmission",
    .guid = GUID,
    .instance_size = sizeof(Transmission),
    .reset = reset,
    .check_state = check_state,
};
