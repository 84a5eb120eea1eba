/* Torsion between needle base and tip: FMI 2.0 co-simulation FMU.
 *
 * Angles are cumulative roll about the needle's distal axis (+z, the insertion direction), right
 * handed: seen by the operator looking down the needle toward the tip, a positive roll turns
 * clockwise. twist = base - tip. Every model starts with the tip at the base angle (twist 0).
 * README.md beside this folder lists the models, their parameters and where the values come from.
 *
 * rigid (0): tip = base.
 * deadband (1): static symmetric backlash of full width 2C (seed section 2.3.2, Fig 2.17 left):
 *   tip = min(max(tip, base - C), base + C), evaluated at the end of each step.
 * asymmetric (2): backlash with different sides (seed section 2.3.3, Fig 2.17 right): the twist
 *   stays in [-C_l, +C_r]: the tip lags C_r behind a base turning positive and C_l behind a base
 *   turning negative ("left"); a reversal waits C_l + C_r.
 * growing (3): symmetric backlash whose full width grows linearly with the insertion from
 *   growing.start_deg to growing.full_deg at full_insertion_mm (seed Fig 3.4), held outside.
 * stick_slip (4): the physical truth model: one lumped tip inertia J on the torsional spring of
 *   the shaft (stiffness k, damping c) with Coulomb friction at the tip, static Ts and kinetic
 *   Tk, both growing linearly with the inserted length. While the needle slides axially the
 *   contact slides too: the friction force opposes the contact's total sliding velocity, so its
 *   torque is Tk r w / sqrt(v^2 + (r w)^2) and stored twist releases during insertion (the
 *   "torsional release" of section 2.3.3). Backward Euler on sub-steps: unconditionally stable
 *   for the stiff shaft, exact sticking (Moreau-type time stepping), deterministic.
 * helical (5): the helical lung needle's truth (seed sections 2.3.3, 3.1.3, Fig 3.4; Reed et al.,
 *   IEEE TBME 2009). The same lumped tip on the shaft's spring with static / kinetic friction,
 *   in units of twist (torques over the stiffness), but: the spring's rest twist is offset by
 *   the helix, (C_r - C_l)/2, so the break-away twists are -C_l and +C_r (asymmetric); the
 *   friction and the offset grow with the inserted length, (1 + g s) / (1 + g s_ref); and the
 *   contact is anisotropic: the axial sliding velocity counts at a fraction eps in the
 *   direction of the friction force, Tk r w / sqrt((eps v)^2 + (r w)^2), so windup persists while
 *   the needle inserts and releases only slowly (eps = 1 is stick_slip's isotropic contact).
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "fmi2_common.h"

#define GUID "{0c6e2a5d-91f4-4d8b-8e3a-2f7b6c1d4e02}"
#define DEG2RAD 0.017453292519943295
#define TWO_PI 6.283185307179586
/* Axial speeds below 1 um/s count as no axial sliding: below the insertion stage's resolution,
 * and it keeps floating-point dust in a held insertion from switching static friction off. */
#define AXIAL_SLIDING_MIN_MM_PER_S 1e-3

enum {
    VR_BASE = 0,
    VR_TIP = 1,
    VR_DEADBAND = 2,
    /* 3 is the Integer model */
    VR_INSERTION = 4,
    VR_TWIST = 5,
    VR_LEFT = 6,
    VR_RIGHT = 7,
    VR_GROW_START = 8,
    VR_GROW_FULL = 9,
    VR_FULL_INSERTION = 10,
    VR_SS_STIFFNESS = 11,
    VR_SS_FREQUENCY = 12,
    VR_SS_DAMPING = 13,
    VR_SS_STATIC = 14,
    VR_SS_STATIC_PER_MM = 15,
    VR_SS_KINETIC_RATIO = 16,
    VR_SS_RADIUS = 17,
    VR_SS_MAX_SUBSTEP = 18,
    VR_HX_LEFT = 19,
    VR_HX_RIGHT = 20,
    VR_HX_REFERENCE = 21,
    VR_HX_GROWTH = 22,
    VR_HX_KINETIC_RATIO = 23,
    VR_HX_AXIAL = 24,
    VR_HX_RADIUS = 25,
    VR_HX_FREQUENCY = 26,
    VR_HX_DAMPING = 27,
    VR_HX_MAX_SUBSTEP = 28,
    VR_HX_CHANNEL = 29,
    VR_FRICTION_SCALE = 30,
    N_REAL = 31
};
enum { VR_MODEL = 3 }; /* Enumeration TorsionModel, via fmi2Set/GetInteger */
enum {
    M_RIGID = 0,
    M_DEADBAND = 1,
    M_ASYMMETRIC = 2,
    M_GROWING = 3,
    M_STICK_SLIP = 4,
    M_HELICAL = 5,
    N_MODELS
};


typedef struct {
    FmuBase base; /* first: see fmi2_common.h */
    fmi2Real r[N_REAL];
    fmi2Integer model;
    /* Inputs at the previous communication point: the step's rates come from their change. */
    double last_base_rad, last_insertion_mm;
    double tip_rate_rad_per_s; /* stick_slip and helical state, with r[VR_TIP] */
} Torsion;

static int is_real_input(fmi2ValueReference r) {
    return r == VR_BASE || r == VR_INSERTION || r == VR_FRICTION_SCALE;
}
static int is_real_output(fmi2ValueReference r) { return r == VR_TIP || r == VR_TWIST; }

/* The FMU's error helper: fmt has one %s (what) and one double conversion (value). */
#define fail(n, fmt, what, value) fmu_fail_value(&(n)->base, (fmt), (what), (value))

/* Start values; keep them equal to modelDescription.xml. README.md says why each is so. */
static void set_defaults(Torsion *n) {
    memset(n->r, 0, sizeof n->r);
    n->r[VR_DEADBAND] = 30.0;
    n->r[VR_LEFT] = 217.0;
    n->r[VR_RIGHT] = 29.0;
    n->r[VR_GROW_START] = 80.0;
    n->r[VR_GROW_FULL] = 150.0;
    n->r[VR_FULL_INSERTION] = 75.0;
    n->r[VR_SS_STIFFNESS] = 2.9;
    n->r[VR_SS_FREQUENCY] = 400.0;
    n->r[VR_SS_DAMPING] = 0.2;
    n->r[VR_SS_STATIC] = 2.1;
    n->r[VR_SS_STATIC_PER_MM] = 0.0245;
    n->r[VR_SS_KINETIC_RATIO] = 0.9;
    n->r[VR_SS_RADIUS] = 0.62;
    n->r[VR_SS_MAX_SUBSTEP] = 5e-5;
    n->r[VR_HX_LEFT] = 217.0;
    n->r[VR_HX_RIGHT] = 29.0;
    n->r[VR_HX_REFERENCE] = 35.0;
    n->r[VR_HX_GROWTH] = 0.011666666666666667;
    n->r[VR_HX_KINETIC_RATIO] = 0.9;
    n->r[VR_HX_AXIAL] = 0.1;
    n->r[VR_HX_RADIUS] = 0.34;
    n->r[VR_HX_FREQUENCY] = 400.0;
    n->r[VR_HX_DAMPING] = 0.2;
    n->r[VR_HX_MAX_SUBSTEP] = 5e-5;
    n->r[VR_HX_CHANNEL] = 1.0;
    n->r[VR_FRICTION_SCALE] = 1.0;
    n->model = M_RIGID;
    n->base.time = 0.0;
    n->last_base_rad = 0.0;
    n->last_insertion_mm = 0.0;
    n->tip_rate_rad_per_s = 0.0;
}

static double clamp(double x, double lo, double hi) { return x < lo ? lo : (x > hi ? hi : x); }

/* Full width (rad) of the growing deadband at an insertion (mm). */
static double growing_width_rad(const Torsion *n, double insertion_mm) {
    double f = clamp(insertion_mm / n->r[VR_FULL_INSERTION], 0.0, 1.0);
    return (n->r[VR_GROW_START] + f * (n->r[VR_GROW_FULL] - n->r[VR_GROW_START])) * DEG2RAD;
}

/* The tip rate w solving a*w + hf*g(w) = b with g(w) = rw/sqrt(v^2 + (rw)^2), the direction of
 * the sliding friction torque at axial speed v: a > 0 and g increasing, so one root, between 0
 * and b/a. Newton from w0 (the last rate) kept inside a shrinking bracket, bisecting where it
 * would leave it; stops at a relative change of 1e-13 or after 60 iterations. exact_root: stop
 * at an exact root (the helical model); stick_slip keeps its original iteration, whose figures
 * (and the calibration bench's stick-slip file) were measured with it. */
static double sliding_rate(double a, double b, double hf, double r, double v, double w0,
                           int exact_root) {
    double lo = b > 0.0 ? 0.0 : b / a, hi = b > 0.0 ? b / a : 0.0;
    double w = w0 > lo && w0 < hi ? w0 : 0.5 * (lo + hi);
    int i;
    if (b == 0.0) return 0.0;
    for (i = 1; i <= 60; i++) {
        double q = sqrt(v * v + r * r * w * w);
        double f = a * w + hf * r * w / q - b;
        double next;
        /* An exact root: stop here (bisecting from it would leave the root; a small axial speed
         * makes the friction's direction steep enough for Newton to land on one). */
        if (exact_root && f == 0.0) break;
        if (f > 0.0) hi = w; else lo = w;
        next = w - f / (a + hf * r * v * v / (q * q * q));
        if (!(next > lo && next < hi)) next = 0.5 * (lo + hi);
        if (fabs(next - w) <= 1e-13 * fabs(next) || (!exact_root && f == 0.0)) {
            w = next;
            break;
        }
        w = next;
    }
    return w;
}

/* Advance the stick_slip model over one communication step of h_s seconds: the base angle and
 * the insertion move linearly from their previous values to the current inputs. */
static void stick_slip_step(Torsion *n, double h_s) {
    const double *p = n->r;
    double k = p[VR_SS_STIFFNESS] * 1e-3;                 /* N m / rad */
    double wn = TWO_PI * p[VR_SS_FREQUENCY];              /* rad / s */
    double inertia = k / (wn * wn);                       /* kg m^2 */
    double damping = 2.0 * p[VR_SS_DAMPING] * k / wn;     /* N m s / rad */
    double radius_m = p[VR_SS_RADIUS] * 1e-3;
    double base0 = n->last_base_rad, base1 = p[VR_BASE];
    double ins0 = n->last_insertion_mm, ins1 = p[VR_INSERTION];
    double base_rate = (base1 - base0) / h_s;
    double axial_mm_per_s = fabs(ins1 - ins0) / h_s;
    double axial_m_per_s = axial_mm_per_s >= AXIAL_SLIDING_MIN_MM_PER_S ? axial_mm_per_s * 1e-3
                                                                        : 0.0;
    int m = (int)ceil(h_s / p[VR_SS_MAX_SUBSTEP] * (1.0 - 1e-12));
    double h, a, tip = p[VR_TIP], w = n->tip_rate_rad_per_s;
    int i;
    if (m < 1) m = 1;
    h = h_s / m;
    a = inertia + h * damping + h * h * k;
    for (i = 1; i <= m; i++) {
        double frac = (double)i / m;
        double base = base0 + frac * (base1 - base0);
        double inserted = fmax(ins0 + frac * (ins1 - ins0), 0.0);
        double t_static = (p[VR_SS_STATIC] + p[VR_SS_STATIC_PER_MM] * inserted) * 1e-3; /* N m */
        double t_kinetic = p[VR_SS_KINETIC_RATIO] * t_static;
        double b = inertia * w + h * (k * (base - tip) + damping * base_rate);
        if (axial_m_per_s > 0.0) {
            w = sliding_rate(a, b, h * t_kinetic, radius_m, axial_m_per_s, w, 0);
        } else if (fabs(b) <= h * t_static) {
            w = 0.0;
        } else {
            w = (b - (b > 0.0 ? h * t_kinetic : -h * t_kinetic)) / a;
        }
        tip += h * w;
    }
    n->r[VR_TIP] = tip;
    n->tip_rate_rad_per_s = w;
}

/* Advance the helical model over one communication step of h_s seconds (see the file header).
 * The equation is stick_slip's divided by the stiffness: with J' = 1/wn^2 and c' = 2 zeta/wn,
 *   J' w' = (base - tip - rest(s)) + c' (base_rate - w) - f,   |f| <= H(s) stuck, f = kappa H(s)
 * sliding (with axial sliding: kappa H g(w), g(w) = r w / sqrt((eps v)^2 + (r w)^2)),
 *   H(s) = (C_l + C_r)/2 G(s), rest(s) = (C_r - C_l)/2 G(s), G(s) = (f + g s)/(1 + g s_ref),
 * f the channel factor: the friction of the working channel (the band at 0 mm) times f, the
 * capstan factor of a bronchoscope bent along the airways (1: as on the bench); the input
 * friction_scale multiplies the whole band (the tissue's grip, another each insertion). */
static void helical_step(Torsion *n, double h_s) {
    const double *p = n->r;
    double wn = TWO_PI * p[VR_HX_FREQUENCY];
    double inertia = 1.0 / (wn * wn);
    double damping = 2.0 * p[VR_HX_DAMPING] / wn;
    double half0 = 0.5 * (p[VR_HX_LEFT] + p[VR_HX_RIGHT]) * DEG2RAD;
    double rest0 = 0.5 * (p[VR_HX_RIGHT] - p[VR_HX_LEFT]) * DEG2RAD;
    double growth = p[VR_HX_GROWTH], reference = 1.0 + growth * p[VR_HX_REFERENCE];
    double channel = p[VR_HX_CHANNEL];
    double friction = p[VR_FRICTION_SCALE];
    double base0 = n->last_base_rad, base1 = p[VR_BASE];
    double ins0 = n->last_insertion_mm, ins1 = p[VR_INSERTION];
    double base_rate = (base1 - base0) / h_s;
    double axial_mm_per_s = fabs(ins1 - ins0) / h_s;
    double effective_axial = axial_mm_per_s >= AXIAL_SLIDING_MIN_MM_PER_S
                                 ? p[VR_HX_AXIAL] * axial_mm_per_s
                                 : 0.0;
    int m = (int)ceil(h_s / p[VR_HX_MAX_SUBSTEP] * (1.0 - 1e-12));
    double h, a, tip = p[VR_TIP], w = n->tip_rate_rad_per_s;
    int i;
    if (m < 1) m = 1;
    h = h_s / m;
    a = inertia + h * damping + h * h;
    for (i = 1; i <= m; i++) {
        double frac = (double)i / m;
        double base = base0 + frac * (base1 - base0);
        double inserted = fmax(ins0 + frac * (ins1 - ins0), 0.0);
        double scale = friction * (channel + growth * inserted) / reference;
        double t_static = half0 * scale;
        double t_kinetic = p[VR_HX_KINETIC_RATIO] * t_static;
        double b = inertia * w + h * ((base - tip - rest0 * scale) + damping * base_rate);
        if (effective_axial > 0.0) {
            w = sliding_rate(a, b, h * t_kinetic, p[VR_HX_RADIUS], effective_axial, w, 1);
        } else if (fabs(b) <= h * t_static) {
            w = 0.0;
        } else {
            w = (b - (b > 0.0 ? h * t_kinetic : -h * t_kinetic)) / a;
        }
        tip += h * w;
    }
    n->r[VR_TIP] = tip;
    n->tip_rate_rad_per_s = w;
}

/* Parameters that must be > 0 and those that must be >= 0, with their names for the log. */
static const struct {
    int vr;
    int strictly_positive;
    const char *message;
} CHECKS[] = {
    {VR_DEADBAND, 0, "deadband_deg: expected >= 0"},
    {VR_LEFT, 0, "asymmetric.left_deg: expected >= 0"},
    {VR_RIGHT, 0, "asymmetric.right_deg: expected >= 0"},
    {VR_GROW_START, 0, "growing.start_deg: expected >= 0"},
    {VR_GROW_FULL, 0, "growing.full_deg: expected >= 0"},
    {VR_FULL_INSERTION, 1, "full_insertion_mm: expected > 0"},
    {VR_SS_STIFFNESS, 1, "stick_slip.stiffness_mNm_per_rad: expected > 0"},
    {VR_SS_FREQUENCY, 1, "stick_slip.frequency_hz: expected > 0"},
    {VR_SS_DAMPING, 0, "stick_slip.damping_ratio: expected >= 0"},
    {VR_SS_STATIC, 0, "stick_slip.static_friction_mNm: expected >= 0"},
    {VR_SS_STATIC_PER_MM, 0, "stick_slip.static_friction_per_mm_mNm: expected >= 0"},
    {VR_SS_KINETIC_RATIO, 0, "stick_slip.kinetic_ratio: expected >= 0"},
    {VR_SS_RADIUS, 1, "stick_slip.contact_radius_mm: expected > 0"},
    {VR_SS_MAX_SUBSTEP, 1, "stick_slip.max_substep_s: expected > 0"},
    {VR_HX_LEFT, 0, "helical.left_deg: expected >= 0"},
    {VR_HX_RIGHT, 0, "helical.right_deg: expected >= 0"},
    {VR_HX_REFERENCE, 0, "helical.reference_insertion_mm: expected >= 0"},
    {VR_HX_GROWTH, 0, "helical.growth_per_mm: expected >= 0"},
    {VR_HX_KINETIC_RATIO, 0, "helical.kinetic_ratio: expected >= 0"},
    {VR_HX_AXIAL, 0, "helical.axial_coupling: expected >= 0"},
    {VR_HX_RADIUS, 1, "helical.contact_radius_mm: expected > 0"},
    {VR_HX_FREQUENCY, 1, "helical.frequency_hz: expected > 0"},
    {VR_HX_DAMPING, 0, "helical.damping_ratio: expected >= 0"},
    {VR_HX_MAX_SUBSTEP, 1, "helical.max_substep_s: expected > 0"},
    {VR_HX_CHANNEL, 0, "helical.channel_factor: expected >= 0"},
};

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Torsion *n = (Torsion *)c;
    size_t i;
    if (n->base.mode != FMU_INIT) return fail(n, "%s%g", "exitInitializationMode: wrong state", 0);
    if (n->model < 0 || n->model >= N_MODELS)
        return fail(n, "%s, got %g",
                    "model: expected 0 (rigid), 1 (deadband), 2 (asymmetric), 3 (growing), "
                    "4 (stick_slip) or 5 (helical)",
                    n->model);
    for (i = 0; i < sizeof CHECKS / sizeof CHECKS[0]; i++) {
        double v = n->r[CHECKS[i].vr];
        if (CHECKS[i].strictly_positive ? !(v > 0.0) : !(v >= 0.0))
            return fail(n, "%s, got %g", CHECKS[i].message, v);
    }
    if (!(n->r[VR_SS_KINETIC_RATIO] <= 1.0))
        return fail(n, "%s, got %g", "stick_slip.kinetic_ratio: expected <= 1",
                    n->r[VR_SS_KINETIC_RATIO]);
    if (!(n->r[VR_HX_KINETIC_RATIO] <= 1.0))
        return fail(n, "%s, got %g", "helical.kinetic_ratio: expected <= 1",
                    n->r[VR_HX_KINETIC_RATIO]);
    n->r[VR_TIP] = n->r[VR_BASE];
    n->r[VR_TWIST] = 0.0;
    n->last_base_rad = n->r[VR_BASE];
    n->last_insertion_mm = n->r[VR_INSERTION];
    n->tip_rate_rad_per_s = 0.0;
    n->base.mode = FMU_STEP;
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    Torsion *n = (Torsion *)c;
    size_t i;
    /* Before the first step the tip sits at the base angle. */
    if (fmu_configuring(&n->base)) {
        n->r[VR_TIP] = n->r[VR_BASE];
        n->r[VR_TWIST] = 0.0;
    }
    for (i = 0; i < nvr; i++) {
        if (vr[i] >= N_REAL || vr[i] == VR_MODEL)
            return fail(n, "%s %g", "getReal: unknown value reference", vr[i]);
        value[i] = n->r[vr[i]];
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    return fmu_get_model_integer(c, vr, nvr, value, VR_MODEL, ((Torsion *)c)->model);
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    Torsion *n = (Torsion *)c;
    int configuring = fmu_configuring(&n->base);
    size_t i;
    for (i = 0; i < nvr; i++) {
        fmi2ValueReference r = vr[i];
        if (r >= N_REAL || r == VR_MODEL || is_real_output(r))
            return fail(n, "%s %g", "setReal: not an input or parameter: value reference", r);
        if (!is_real_input(r) && !configuring)
            return fail(n, "%s %g", "setReal: fixed parameter after initialization, vr", r);
        n->r[r] = value[i];
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    return fmu_set_model_integer(c, vr, nvr, value, VR_MODEL, &((Torsion *)c)->model);
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    Torsion *n = (Torsion *)c;
    double base, tip, half;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (n->base.mode != FMU_STEP) return fail(n, "%s%g", "doStep: not initialized", 0);
    if (!(communicationStepSize > 0.0))
        return fail(n, "%s, got %g", "doStep: expected a step size > 0", communicationStepSize);
    base = n->r[VR_BASE];
    tip = n->r[VR_TIP];
    switch (n->model) {
    case M_RIGID:
        tip = base;
        break;
    case M_DEADBAND:
        half = 0.5 * n->r[VR_DEADBAND] * DEG2RAD;
        tip = clamp(tip, base - half, base + half);
        break;
    case M_ASYMMETRIC:
        /* twist = base - tip in [-C_l, +C_r] */
        tip = clamp(tip, base - n->r[VR_RIGHT] * DEG2RAD, base + n->r[VR_LEFT] * DEG2RAD);
        break;
    case M_GROWING:
        half = 0.5 * growing_width_rad(n, n->r[VR_INSERTION]);
        tip = clamp(tip, base - half, base + half);
        break;
    case M_STICK_SLIP:
        stick_slip_step(n, communicationStepSize);
        tip = n->r[VR_TIP];
        break;
    default:
        if (!(n->r[VR_FRICTION_SCALE] > 0.0) || !isfinite(n->r[VR_FRICTION_SCALE]))
            return fail(n, "%s, got %g", "doStep: friction_scale: expected a finite value > 0",
                        n->r[VR_FRICTION_SCALE]);
        helical_step(n, communicationStepSize);
        tip = n->r[VR_TIP];
        break;
    }
    n->r[VR_TIP] = tip;
    n->r[VR_TWIST] = base - tip;
    n->last_base_rad = base;
    n->last_insertion_mm = n->r[VR_INSERTION];
    n->base.time = currentCommunicationPoint + communicationStepSize;
    return fmi2OK;
}

static void reset(FmuBase *base) { set_defaults((Torsion *)base); }

/* A state about to be set: its model, which step() switches on (fmi2_common.h). */
static int check_state(const FmuBase *base, char *why, size_t size) {
    const Torsion *n = (const Torsion *)base;
    if (n->model < 0 || n->model >= N_MODELS) {
        snprintf(why, size, "expected a model of 0 to %d, got %d", N_MODELS - 1, (int)n->model);
        return 1;
    }
    return 0;
}

const FmuModel FMU_MODEL = {
    .name = "torsion", .guid = GUID, .instance_size = sizeof(Torsion), .reset = reset,
    .check_state = check_state,
};
