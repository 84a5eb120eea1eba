/* A test FMU (FMI 2.0 co-simulation) with inputs, outputs and parameters of every FMI 2.0 type,
 * on the shared scaffold of fmus/common. Each doStep(t, h):
 *
 *   y           += gain * u * h while enable
 *   steps       += 1
 *   count_out    = count_in + offset_count + steps
 *   mode_out     = mode_in, or default_mode when mode_in is off (1)
 *   enabled_out  = enable xor invert
 *   label_out    = prefix + label_in + ":" + steps
 *
 * Like the Reference FMUs it is strict: a doStep whose currentCommunicationPoint is not where the
 * previous step ended (or the experiment's start) fails, and says so in its log. With
 * fail_at_s >= 0, a doStep at t >= fail_at_s fails with a logged reason (for the error path).
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "fmi2_common.h"

#define GUID "{5b1e7c3a-2d4f-4e8a-9b6c-7d0e1f2a3b4c}"
#define LABEL_BYTES 64
#define PREFIX_BYTES 32
#define OUT_BYTES 128

enum { R_U = 0, R_Y = 1, R_GAIN = 2, R_FAIL_AT = 3, N_REAL };
enum { I_COUNT_IN = 0, I_COUNT_OUT = 1, I_OFFSET = 2, I_MODE_IN = 3, I_MODE_OUT = 4, I_DEFAULT = 5,
       N_INT };
enum { B_ENABLE = 0, B_ENABLED_OUT = 1, B_INVERT = 2, N_BOOL };
enum { S_LABEL_IN = 0, S_LABEL_OUT = 1, S_PREFIX = 2, N_STRING };
enum { MODE_OFF = 1, MODE_SLOW = 2, MODE_FAST = 3 };

typedef struct {
    FmuBase base; /* first: see fmi2_common.h */
    double r[N_REAL];
    fmi2Integer i[N_INT];
    fmi2Boolean b[N_BOOL];
    char label_in[LABEL_BYTES];
    char prefix[PREFIX_BYTES];
    char label_out[OUT_BYTES];
    long steps;
} Typed;

static void reset(FmuBase *base) {
    Typed *m = (Typed *)base;
    memset(m->r, 0, sizeof m->r);
    m->r[R_GAIN] = 2.0;
    m->r[R_FAIL_AT] = -1.0;
    memset(m->i, 0, sizeof m->i);
    m->i[I_OFFSET] = 5;
    m->i[I_MODE_IN] = MODE_OFF;
    m->i[I_DEFAULT] = MODE_SLOW;
    m->b[B_ENABLE] = fmi2True;
    m->b[B_ENABLED_OUT] = fmi2False;
    m->b[B_INVERT] = fmi2False;
    strcpy(m->label_in, "a");
    strcpy(m->prefix, "tag-");
    m->label_out[0] = 0;
    m->steps = 0;
}

static void outputs(Typed *m) {
    m->i[I_COUNT_OUT] = m->i[I_COUNT_IN] + m->i[I_OFFSET] + (fmi2Integer)m->steps;
    m->i[I_MODE_OUT] = m->i[I_MODE_IN] == MODE_OFF ? m->i[I_DEFAULT] : m->i[I_MODE_IN];
    m->b[B_ENABLED_OUT] = (m->b[B_ENABLE] != 0) != (m->b[B_INVERT] != 0);
    snprintf(m->label_out, sizeof m->label_out, "%s%s:%ld", m->prefix, m->label_in, m->steps);
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Typed *m = (Typed *)c;
    if (m->base.mode != FMU_INIT)
        return fmu_fail(&m->base, "exitInitializationMode: expected initialization mode");
    if (m->i[I_MODE_IN] < MODE_OFF || m->i[I_MODE_IN] > MODE_FAST)
        return fmu_fail(&m->base, "mode_in: expected 1, 2 or 3, got %d", m->i[I_MODE_IN]);
    outputs(m);
    m->base.mode = FMU_STEP;
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    Typed *m = (Typed *)c;
    size_t k;
    for (k = 0; k < nvr; k++) {
        if (vr[k] >= N_REAL) return fmu_fail(&m->base, "getReal: unknown value reference %u", vr[k]);
        value[k] = m->r[vr[k]];
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    Typed *m = (Typed *)c;
    size_t k;
    for (k = 0; k < nvr; k++) {
        if (vr[k] == R_Y || vr[k] >= N_REAL)
            return fmu_fail(&m->base, "setReal: value reference %u cannot be set", vr[k]);
        if (vr[k] != R_U && !fmu_configuring(&m->base))
            return fmu_fail(&m->base, "setReal: parameter %u is fixed after initialization",
                            vr[k]);
        if (vr[k] == R_GAIN && !(value[k] >= 0.0 && value[k] <= 10.0))
            return fmu_fail(&m->base, "gain: expected a value in [0, 10], got %g", value[k]);
        m->r[vr[k]] = value[k];
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    Typed *m = (Typed *)c;
    size_t k;
    for (k = 0; k < nvr; k++) {
        if (vr[k] >= N_INT)
            return fmu_fail(&m->base, "getInteger: unknown value reference %u", vr[k]);
        value[k] = m->i[vr[k]];
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    Typed *m = (Typed *)c;
    size_t k;
    for (k = 0; k < nvr; k++) {
        fmi2ValueReference r = vr[k];
        if (r >= N_INT || r == I_COUNT_OUT || r == I_MODE_OUT)
            return fmu_fail(&m->base, "setInteger: value reference %u cannot be set", r);
        if ((r == I_OFFSET || r == I_DEFAULT) && !fmu_configuring(&m->base))
            return fmu_fail(&m->base, "setInteger: parameter %u is fixed after initialization", r);
        if ((r == I_MODE_IN || r == I_DEFAULT) && (value[k] < MODE_OFF || value[k] > MODE_FAST))
            return fmu_fail(&m->base, "setInteger: expected a Mode 1, 2 or 3 at value reference "
                            "%u, got %d", r, value[k]);
        m->i[r] = value[k];
    }
    return fmi2OK;
}

static fmi2Status get_boolean(FmuBase *base, const fmi2ValueReference vr[], size_t nvr,
                              fmi2Boolean value[]) {
    Typed *m = (Typed *)base;
    size_t k;
    for (k = 0; k < nvr; k++) {
        if (vr[k] >= N_BOOL) return fmu_fail(base, "getBoolean: unknown value reference %u", vr[k]);
        value[k] = m->b[vr[k]];
    }
    return fmi2OK;
}

static fmi2Status set_boolean(FmuBase *base, const fmi2ValueReference vr[], size_t nvr,
                              const fmi2Boolean value[]) {
    Typed *m = (Typed *)base;
    size_t k;
    for (k = 0; k < nvr; k++) {
        if (vr[k] >= N_BOOL || vr[k] == B_ENABLED_OUT)
            return fmu_fail(base, "setBoolean: value reference %u cannot be set", vr[k]);
        if (vr[k] == B_INVERT && !fmu_configuring(base))
            return fmu_fail(base, "setBoolean: invert is fixed after initialization");
        m->b[vr[k]] = value[k] ? fmi2True : fmi2False;
    }
    return fmi2OK;
}

static fmi2Status get_string(FmuBase *base, const fmi2ValueReference vr[], size_t nvr,
                             fmi2String value[]) {
    Typed *m = (Typed *)base;
    size_t k;
    for (k = 0; k < nvr; k++) {
        if (vr[k] == S_LABEL_IN) value[k] = m->label_in;
        else if (vr[k] == S_LABEL_OUT) value[k] = m->label_out;
        else if (vr[k] == S_PREFIX) value[k] = m->prefix;
        else return fmu_fail(base, "getString: unknown value reference %u", vr[k]);
    }
    return fmi2OK;
}

static fmi2Status copy_string(FmuBase *base, char *to, size_t room, fmi2String from,
                              const char *what) {
    if (from == NULL) return fmu_fail(base, "setString: %s: expected a string, got NULL", what);
    if (strlen(from) >= room)
        return fmu_fail(base, "setString: %s: expected at most %zu bytes, got %zu", what,
                        room - 1, strlen(from));
    strcpy(to, from);
    return fmi2OK;
}

static fmi2Status set_string(FmuBase *base, const fmi2ValueReference vr[], size_t nvr,
                             const fmi2String value[]) {
    Typed *m = (Typed *)base;
    size_t k;
    for (k = 0; k < nvr; k++) {
        fmi2Status status;
        if (vr[k] == S_LABEL_IN) {
            status = copy_string(base, m->label_in, sizeof m->label_in, value[k], "label_in");
        } else if (vr[k] == S_PREFIX) {
            if (!fmu_configuring(base))
                return fmu_fail(base, "setString: prefix is fixed after initialization");
            status = copy_string(base, m->prefix, sizeof m->prefix, value[k], "prefix");
        } else {
            return fmu_fail(base, "setString: value reference %u cannot be set", vr[k]);
        }
        if (status != fmi2OK) return status;
    }
    return fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    Typed *m = (Typed *)c;
    double t = currentCommunicationPoint, h = communicationStepSize;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (m->base.mode != FMU_STEP) return fmu_fail(&m->base, "doStep: not initialized");
    if (fabs(t - m->base.time) > 1e-12 * (1.0 + fabs(t)))
        return fmu_fail(&m->base, "Expected currentCommunicationPoint = %.16g but was %.16g",
                        m->base.time, t);
    if (!(h > 0.0)) return fmu_fail(&m->base, "doStep: expected a step size > 0, got %g", h);
    if (m->r[R_FAIL_AT] >= 0.0 && t >= m->r[R_FAIL_AT])
        return fmu_fail(&m->base, "fail_at_s = %g reached at t = %g: failing as asked",
                        m->r[R_FAIL_AT], t);
    if (m->b[B_ENABLE]) m->r[R_Y] += m->r[R_GAIN] * m->r[R_U] * h;
    m->steps += 1;
    outputs(m);
    m->base.time = t + h;
    return fmi2OK;
}

const FmuModel FMU_MODEL = {
    .name = "typed",
    .guid = GUID,
    .instance_size = sizeof(Typed),
    .reset = reset,
    .get_boolean = get_boolean,
    .set_boolean = set_boolean,
    .get_string = get_string,
    .set_string = set_string,
};
