/* A permanent-magnet DC motor driving an inertia: FMI 2.0 co-simulation FMU.
 *
 * Built from the same scaffold as the needle twin's FMUs (fmus/common: fmi2_common.h), which
 * implements every fmi2* function that all of them share; this file keeps the model.
 *
 *   L di/dt = V - R i - Ke w           armature current i (A), voltage V (V)
 *   J dw/dt = Kt i - b w - T_load      shaft speed w (rad/s), load torque T_load (N m)
 *   dtheta/dt = w                      shaft angle theta (rad), cumulative
 *
 * The inputs (voltage, load torque) are held over a communication step; the state advances by
 * classic RK4 on sub-steps of at most max_substep_s. The outputs describe the end of the step.
 */
#include <math.h>
#include <string.h>

#include "fmi2_common.h"

#define GUID "{6f1d2c3b-8a4e-4b7f-9c10-5d2e7a9b3c41}"

enum {
    VR_VOLTAGE = 0,
    VR_LOAD = 1,
    VR_SPEED = 2,
    VR_ANGLE = 3,
    VR_CURRENT = 4,
    VR_R = 5,
    VR_L = 6,
    VR_KT = 7,
    VR_KE = 8,
    VR_J = 9,
    VR_B = 10,
    VR_MAX_SUBSTEP = 11,
    N_REAL = 12
};

typedef struct {
    FmuBase base; /* first: see fmi2_common.h */
    fmi2Real r[N_REAL];
} Motor;

static int is_real_input(fmi2ValueReference r) { return r == VR_VOLTAGE || r == VR_LOAD; }
static int is_real_output(fmi2ValueReference r) {
    return r == VR_SPEED || r == VR_ANGLE || r == VR_CURRENT;
}

#define fail(m, fmt, what, value) fmu_fail_value(&(m)->base, (fmt), (what), (value))

/* Start values; keep them equal to modelDescription.xml. */
static void set_defaults(Motor *m) {
    memset(m->r, 0, sizeof m->r);
    m->r[VR_R] = 1.0;
    m->r[VR_L] = 0.5e-3;
    m->r[VR_KT] = 0.05;
    m->r[VR_KE] = 0.05;
    m->r[VR_J] = 2e-5;
    m->r[VR_B] = 1e-5;
    m->r[VR_MAX_SUBSTEP] = 1e-4;
    m->base.time = 0.0;
}

/* d/dt of (i, w, theta) at state x under the held inputs. */
static void derivative(const Motor *m, const double x[3], double dx[3]) {
    const double *p = m->r;
    dx[0] = (p[VR_VOLTAGE] - p[VR_R] * x[0] - p[VR_KE] * x[1]) / p[VR_L];
    dx[1] = (p[VR_KT] * x[0] - p[VR_B] * x[1] - p[VR_LOAD]) / p[VR_J];
    dx[2] = x[1];
}

static void rk4(const Motor *m, double x[3], double h) {
    double k1[3], k2[3], k3[3], k4[3], y[3];
    int j;
    derivative(m, x, k1);
    for (j = 0; j < 3; j++) y[j] = x[j] + 0.5 * h * k1[j];
    derivative(m, y, k2);
    for (j = 0; j < 3; j++) y[j] = x[j] + 0.5 * h * k2[j];
    derivative(m, y, k3);
    for (j = 0; j < 3; j++) y[j] = x[j] + h * k3[j];
    derivative(m, y, k4);
    for (j = 0; j < 3; j++) x[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
}

static const struct {
    int vr;
    int strictly_positive;
    const char *message;
} CHECKS[] = {
    {VR_R, 1, "resistance_ohm: expected > 0"},
    {VR_L, 1, "inductance_h: expected > 0"},
    {VR_KT, 1, "torque_constant_nm_per_a: expected > 0"},
    {VR_KE, 1, "back_emf_v_s_per_rad: expected > 0"},
    {VR_J, 1, "inertia_kg_m2: expected > 0"},
    {VR_B, 0, "viscous_friction_nm_s_per_rad: expected >= 0"},
    {VR_MAX_SUBSTEP, 1, "max_substep_s: expected > 0"},
};

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Motor *m = (Motor *)c;
    size_t i;
    if (m->base.mode != FMU_INIT) return fail(m, "%s%g", "exitInitializationMode: wrong state", 0);
    for (i = 0; i < sizeof CHECKS / sizeof CHECKS[0]; i++) {
        double v = m->r[CHECKS[i].vr];
        if (CHECKS[i].strictly_positive ? !(v > 0.0) : !(v >= 0.0))
            return fail(m, "%s, got %g", CHECKS[i].message, v);
    }
    m->base.mode = FMU_STEP;
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    Motor *m = (Motor *)c;
    size_t i;
    for (i = 0; i < nvr; i++) {
        if (vr[i] >= N_REAL) return fail(m, "%s %g", "getReal: unknown value reference", vr[i]);
        value[i] = m->r[vr[i]];
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    Motor *m = (Motor *)c;
    int configuring = fmu_configuring(&m->base);
    size_t i;
    for (i = 0; i < nvr; i++) {
        fmi2ValueReference r = vr[i];
        if (r >= N_REAL || is_real_output(r))
            return fail(m, "%s %g", "setReal: not an input or parameter: value reference", r);
        if (!is_real_input(r) && !configuring)
            return fail(m, "%s %g", "setReal: fixed parameter after initialization, vr", r);
        m->r[r] = value[i];
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    (void)vr;
    (void)value;
    return fmu_no_variables(&((Motor *)c)->base, nvr, "getInteger: the motor has no Integer variables");
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    (void)vr;
    (void)value;
    return fmu_no_variables(&((Motor *)c)->base, nvr, "setInteger: the motor has no Integer variables");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    Motor *m = (Motor *)c;
    double x[3], h;
    int n, i;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (m->base.mode != FMU_STEP) return fail(m, "%s%g", "doStep: not initialized", 0);
    if (!(communicationStepSize > 0.0))
        return fail(m, "%s, got %g", "doStep: expected a step size > 0", communicationStepSize);
    n = (int)ceil(communicationStepSize / m->r[VR_MAX_SUBSTEP] * (1.0 - 1e-12));
    if (n < 1) n = 1;
    h = communicationStepSize / n;
    x[0] = m->r[VR_CURRENT];
    x[1] = m->r[VR_SPEED];
    x[2] = m->r[VR_ANGLE];
    for (i = 0; i < n; i++) rk4(m, x, h);
    if (!(isfinite(x[0]) && isfinite(x[1]) && isfinite(x[2])))
        return fail(m, "%s %g", "doStep: the state is no longer finite at t =",
                    currentCommunicationPoint + communicationStepSize);
    m->r[VR_CURRENT] = x[0];
    m->r[VR_SPEED] = x[1];
    m->r[VR_ANGLE] = x[2];
    m->base.time = currentCommunicationPoint + communicationStepSize;
    return fmi2OK;
}

static void reset(FmuBase *base) { set_defaults((Motor *)base); }

const FmuModel FMU_MODEL = {"dcmotor", GUID, sizeof(Motor), reset};
