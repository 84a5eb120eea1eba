/* Ventilated lung: FMI 2.0 co-simulation FMU.
 *
 * A volume-controlled ventilator (constant inspiratory flow, passive expiration) on a
 * single-compartment lung of compliance C and resistance R, with end-inspiratory breath holds
 * that leak (seed section 2.3.5). Volumes are above the end-expiratory volume at PEEP.
 *
 * Breath k starts an inspiration at s_k and delivers V_k = tidal + std z_k at the constant flow
 * Q_k = V_k / T_i (T_i = T ie/(1+ie), T = 60/rate); expiration is passive toward PEEP,
 * V = V_e exp(-tau/(R C)), until s_{k+1} = s_k + T. z_k is a standard normal truncated at +-3
 * that depends only on (seed, k) (a counter-based splitmix64 hash and Box-Muller), so a breath's
 * volume does not depend on the communication step or on the holds before it.
 *
 * A hold request (breath_hold >= 0.5) turns the next end of inspiration (the current one during
 * inspiration) into a hold at the plateau V_p, held while the request stays: V = V_p until
 * leak_onset_s, then V_p exp(-(t_hold - onset)/leak_tau). Releasing it starts an expiration at
 * the step's start; the next breath follows one expiratory time T_e = T - T_i later, so the
 * cycle resumes re-anchored at the release.
 *
 * Phase changes are handled at their exact instants inside a step, and every value is analytic
 * in the time since its phase began, so results do not depend on the communication step.
 * README.md beside this folder has the equations, parameters and sources.
 */
#include <math.h>
#include <stdio.h>
#include <stdint.h>
#include <string.h>

#include "fmi2_common.h"

#define GUID "{3980afbc-0599-4a3a-9cab-aa98036cbedd}"
#define TWO_PI 6.283185307179586
/* A phase boundary within 1 ns of a communication point counts as reached: the importer's
 * instants are integer nanoseconds turned into seconds, and sums of phase durations carry
 * rounding far below that. */
#define TIME_EPS_S 1e-9
#define Z_TRUNCATION 3.0

enum {
    VR_HOLD = 0,
    VR_VOLUME = 1,
    VR_PRESSURE = 2,
    VR_PHASE = 3,
    VR_HOLD_TIME = 4,
    VR_TIDAL = 5,
    VR_RATE = 6,
    VR_PEEP = 7,
    VR_IE = 8,
    VR_COMPLIANCE = 9,
    VR_RESISTANCE = 10,
    VR_LEAK_ONSET = 11,
    VR_LEAK_TAU = 12,
    VR_STD = 13,
    N_REAL = 14
};
enum { VR_SEED = 0 }; /* the one Integer variable */
enum { PH_EXPIRATION = 0, PH_INSPIRATION = 1, PH_HOLD = 2 };

typedef struct {
    FmuBase base; /* first: see fmi2_common.h */
    fmi2Real r[N_REAL];
    fmi2Integer seed;
    int phase;
    double phase_start_s;  /* when the current phase began */
    double phase_end_s;    /* when inspiration or expiration ends (unused in a hold) */
    double next_breath_s;  /* start of the next inspiration (set by inspiration and release) */
    double start_volume_ml; /* volume when the current phase began (the plateau in a hold) */
    double flow_ml_per_s;  /* inspiratory flow of the current breath */
    long breath;           /* index of the current (or last) breath, -1 before the first */
} Lung;

static int is_real_output(fmi2ValueReference r) { return r >= VR_VOLUME && r <= VR_HOLD_TIME; }

#define fail(n, fmt, what, value) fmu_fail_value(&(n)->base, (fmt), (what), (value))

/* Start values; keep them equal to modelDescription.xml. README.md says why each is so. */
static void set_defaults(Lung *n) {
    memset(n->r, 0, sizeof n->r);
    n->r[VR_TIDAL] = 750.0;
    n->r[VR_RATE] = 15.0;
    n->r[VR_PEEP] = 10.0;
    n->r[VR_IE] = 0.5;
    n->r[VR_COMPLIANCE] = 45.0;
    n->r[VR_RESISTANCE] = 5.0;
    n->r[VR_LEAK_ONSET] = 10.0;
    n->r[VR_LEAK_TAU] = 30.0;
    n->r[VR_STD] = 10.0;
    n->seed = 0;
    n->phase = PH_INSPIRATION;
    n->phase_start_s = n->phase_end_s = n->next_breath_s = 0.0;
    n->start_volume_ml = n->flow_ml_per_s = 0.0;
    n->breath = -1;
    n->base.time = 0.0;
}

static double period_s(const Lung *n) { return 60.0 / n->r[VR_RATE]; }
static double inspiratory_s(const Lung *n) {
    return period_s(n) * n->r[VR_IE] / (1.0 + n->r[VR_IE]);
}
static double rc_s(const Lung *n) { return n->r[VR_RESISTANCE] * n->r[VR_COMPLIANCE] * 1e-3; }

static uint64_t splitmix64(uint64_t x) {
    x += 0x9E3779B97F4A7C15ULL;
    x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ULL;
    x = (x ^ (x >> 27)) * 0x94D049BB133111EBULL;
    return x ^ (x >> 31);
}

/* Uniform in (0, 1), a pure function of (seed, breath, draw). */
static double uniform(fmi2Integer seed, long breath, int draw) {
    uint64_t key = splitmix64((uint64_t)(int64_t)seed) ^ ((uint64_t)breath * 2u + (uint64_t)draw);
    return ((double)(splitmix64(key) >> 11) + 0.5) * 0x1.0p-53;
}

/* The delivered volume of breath k: tidal + std z_k, z_k standard normal truncated at +-3. */
static double breath_volume_ml(const Lung *n, long breath) {
    double u1 = uniform(n->seed, breath, 0), u2 = uniform(n->seed, breath, 1);
    double z = sqrt(-2.0 * log(u1)) * cos(TWO_PI * u2);
    if (z > Z_TRUNCATION) z = Z_TRUNCATION;
    if (z < -Z_TRUNCATION) z = -Z_TRUNCATION;
    return n->r[VR_TIDAL] + n->r[VR_STD] * z;
}

/* Volume at time t (s) in the current phase. */
static double volume_at(const Lung *n, double t) {
    double tau = t - n->phase_start_s;
    double over;
    switch (n->phase) {
    case PH_INSPIRATION:
        return n->start_volume_ml + n->flow_ml_per_s * tau;
    case PH_EXPIRATION:
        return n->start_volume_ml * exp(-tau / rc_s(n));
    default:
        over = tau - n->r[VR_LEAK_ONSET];
        return over > 0.0 ? n->start_volume_ml * exp(-over / n->r[VR_LEAK_TAU])
                          : n->start_volume_ml;
    }
}

static void start_inspiration(Lung *n, double t) {
    double v = volume_at(n, t);
    n->breath += 1;
    n->phase = PH_INSPIRATION;
    n->phase_start_s = t;
    n->phase_end_s = t + inspiratory_s(n);
    n->next_breath_s = t + period_s(n);
    n->start_volume_ml = v;
    n->flow_ml_per_s = breath_volume_ml(n, n->breath) / inspiratory_s(n);
}

/* Expiration from the current volume at t, until next_breath_s (already set). */
static void start_expiration(Lung *n, double t) {
    double v = volume_at(n, t);
    n->phase = PH_EXPIRATION;
    n->phase_start_s = t;
    n->phase_end_s = n->next_breath_s;
    n->start_volume_ml = v;
}

static void start_hold(Lung *n, double t) {
    double v = volume_at(n, t);
    n->phase = PH_HOLD;
    n->phase_start_s = t;
    n->start_volume_ml = v;
}

/* The outputs at time t. */
static void update_outputs(Lung *n, double t) {
    double v = volume_at(n, t);
    double p = n->r[VR_PEEP];
    if (n->phase == PH_INSPIRATION)
        p += v / n->r[VR_COMPLIANCE] + n->r[VR_RESISTANCE] * n->flow_ml_per_s * 1e-3;
    else if (n->phase == PH_HOLD)
        p += v / n->r[VR_COMPLIANCE];
    n->r[VR_VOLUME] = v;
    n->r[VR_PRESSURE] = p;
    n->r[VR_PHASE] = n->phase;
    n->r[VR_HOLD_TIME] = n->phase == PH_HOLD ? t - n->phase_start_s : 0.0;
}

/* Parameters that must be > 0 and those that must be >= 0, with their names for the log. */
static const struct {
    int vr;
    int strictly_positive;
    const char *message;
} CHECKS[] = {
    {VR_TIDAL, 1, "tidal_volume_ml: expected > 0"},
    {VR_RATE, 1, "rate_bpm: expected > 0"},
    {VR_IE, 1, "ie_ratio: expected > 0"},
    {VR_COMPLIANCE, 1, "compliance_ml_per_cmH2O: expected > 0"},
    {VR_RESISTANCE, 1, "resistance_cmH2O_s_per_L: expected > 0"},
    {VR_LEAK_ONSET, 0, "leak_onset_s: expected >= 0"},
    {VR_LEAK_TAU, 1, "leak_time_constant_s: expected > 0"},
    {VR_STD, 0, "breath_volume_std_ml: expected >= 0"},
};

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Lung *n = (Lung *)c;
    double peep = n->r[VR_PEEP];
    size_t i;
    if (n->base.mode != FMU_INIT) return fail(n, "%s%g", "exitInitializationMode: wrong state", 0);
    for (i = 0; i < sizeof CHECKS / sizeof CHECKS[0]; i++) {
        double v = n->r[CHECKS[i].vr];
        if (CHECKS[i].strictly_positive ? !(v > 0.0) : !(v >= 0.0))
            return fail(n, "%s, got %g", CHECKS[i].message, v);
    }
    if (!(peep == 0.0 || peep == 5.0 || peep == 10.0))
        return fail(n, "%s, got %g",
                    "peep_cmH2O: expected 0, 5 or 10 (the settings of seed section 2.3.5)", peep);
    if (!(n->r[VR_STD] <= 0.25 * n->r[VR_TIDAL]))
        return fail(n, "%s, got %g",
                    "breath_volume_std_ml: expected at most tidal_volume_ml / 4 (every breath "
                    "then delivers a positive volume)",
                    n->r[VR_STD]);
    n->breath = -1;
    n->phase = PH_EXPIRATION; /* empty lung: start_inspiration begins at volume 0 */
    n->phase_start_s = n->base.time;
    n->start_volume_ml = 0.0;
    start_inspiration(n, n->base.time);
    update_outputs(n, n->base.time);
    n->base.mode = FMU_STEP;
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    Lung *n = (Lung *)c;
    size_t i;
    /* Before initialization ends: the empty lung at the start of its first inspiration. */
    if (fmu_configuring(&n->base)) {
        n->r[VR_VOLUME] = 0.0;
        n->r[VR_PRESSURE] = n->r[VR_PEEP];
        n->r[VR_PHASE] = PH_INSPIRATION;
        n->r[VR_HOLD_TIME] = 0.0;
    }
    for (i = 0; i < nvr; i++) {
        if (vr[i] >= N_REAL) return fail(n, "%s %g", "getReal: unknown value reference", vr[i]);
        value[i] = n->r[vr[i]];
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    Lung *n = (Lung *)c;
    int configuring = fmu_configuring(&n->base);
    size_t i;
    for (i = 0; i < nvr; i++) {
        fmi2ValueReference r = vr[i];
        if (r >= N_REAL || is_real_output(r))
            return fail(n, "%s %g", "setReal: not an input or parameter: value reference", r);
        if (r != VR_HOLD && !configuring)
            return fail(n, "%s %g", "setReal: fixed parameter after initialization, vr", r);
        n->r[r] = value[i];
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    Lung *n = (Lung *)c;
    size_t i;
    for (i = 0; i < nvr; i++) {
        if (vr[i] != VR_SEED)
            return fail(n, "%s %g", "getInteger: unknown value reference", vr[i]);
        value[i] = n->seed;
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    Lung *n = (Lung *)c;
    size_t i;
    for (i = 0; i < nvr; i++) {
        if (vr[i] != VR_SEED)
            return fail(n, "%s %g", "setInteger: unknown value reference", vr[i]);
        if (!fmu_configuring(&n->base))
            return fail(n, "%s%g", "setInteger: seed is fixed after initialization", 0);
        n->seed = value[i];
    }
    return fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    Lung *n = (Lung *)c;
    double t = currentCommunicationPoint, t_end = t + communicationStepSize;
    int hold = n->r[VR_HOLD] >= 0.5;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (n->base.mode != FMU_STEP) return fail(n, "%s%g", "doStep: not initialized", 0);
    if (!(communicationStepSize > 0.0))
        return fail(n, "%s, got %g", "doStep: expected a step size > 0", communicationStepSize);
    if (n->phase == PH_HOLD && !hold) {
        n->next_breath_s = t + (period_s(n) - inspiratory_s(n));
        start_expiration(n, t);
    }
    while (n->phase != PH_HOLD && n->phase_end_s <= t_end + TIME_EPS_S) {
        double boundary = n->phase_end_s;
        if (n->phase == PH_EXPIRATION)
            start_inspiration(n, boundary);
        else if (hold)
            start_hold(n, boundary);
        else
            start_expiration(n, boundary);
    }
    update_outputs(n, t_end);
    n->base.time = t_end;
    return fmi2OK;
}

static void reset(FmuBase *base) { set_defaults((Lung *)base); }

/* A state about to be set: its phase and breath index (fmi2_common.h). */
static int check_state(const FmuBase *base, char *why, size_t size) {
    const Lung *n = (const Lung *)base;
    if (n->phase < PH_EXPIRATION || n->phase > PH_HOLD || n->breath < -1) {
        snprintf(why, size, "expected a phase of 0 to 2 and a breath >= -1, got %d, %ld",
                 n->phase, n->breath);
        return 1;
    }
    return 0;
}

const FmuModel FMU_MODEL = {
    .name = "lung", .guid = GUID, .instance_size = sizeof(Lung), .reset = reset,
    .check_state = check_state,
};
