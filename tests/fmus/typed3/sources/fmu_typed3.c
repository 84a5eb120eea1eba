/* A test FMU (FMI 3.0 co-simulation) with Float32, Float64 arrays, Int16, Int32, Int64, UInt64,
 * Boolean, String and Enumeration variables. Each doStep(t, h):
 *
 *   y          += gain * (u + w[0] weights[0] + w[1] weights[1]) * h while enable
 *   pos         = (y, 2 y, 3 y)
 *   steps      += 1
 *   count_out   = count_in + offset + steps        ticks = 1000 steps     big = 2^40 + steps
 *   enabled_out = enable                           mode_out = mode_in, fast when mode_in is off
 *   label_out   = label_in + "#" + steps
 *
 * Strict about communication points (a doStep not at the end of the previous one fails, with a
 * logged reason). The FMU state is a copy of the instance from `mode` on (plain values only).
 * The functions it does not support are in fmi3_stubs.c.
 */
#include <math.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"

#define TOKEN "{8c2d4e6f-1a3b-4c5d-8e9f-0a1b2c3d4e5f}"
#define STATE_MAGIC "typed3-state-01"

enum { VR_TIME = 0, VR_U = 1, VR_W = 2, VR_Y = 3, VR_POS = 4, VR_GAIN = 5, VR_COUNT_IN = 6,
       VR_COUNT_OUT = 7, VR_TICKS = 8, VR_OFFSET = 9, VR_ENABLE = 10, VR_ENABLED_OUT = 11,
       VR_LABEL_IN = 12, VR_LABEL_OUT = 13, VR_MODE_IN = 14, VR_MODE_OUT = 15, VR_WEIGHTS = 16,
       VR_BIG = 17 };
enum { MODE_OFF = 1, MODE_FAST = 3 };
typedef enum { INSTANTIATED, INITIALIZATION, STEP, TERMINATED } Mode;

typedef struct {
    char *name;
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log;
    /* the state: from here on */
    Mode mode;
    double time;
    double u, w[2], y, pos[3], weights[2];
    float gain;
    int16_t count_in;
    int32_t count_out, offset;
    uint64_t ticks;
    int64_t big, mode_in, mode_out;
    fmi3Boolean enable, enabled_out;
    char label_in[64], label_out[96];
    long steps;
} Model;

#define STATE_OFFSET offsetof(Model, mode)
#define STATE_BYTES (sizeof(Model) - STATE_OFFSET)

static fmi3Status fail(Model *m, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static fmi3Status fail(Model *m, const char *fmt, ...) {
    char text[400];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(text, sizeof text, fmt, ap);
    va_end(ap);
    if (m->log) m->log(m->env, fmi3Error, "logStatusError", text);
    return fmi3Error;
}

static void outputs(Model *m) {
    m->pos[0] = m->y;
    m->pos[1] = 2.0 * m->y;
    m->pos[2] = 3.0 * m->y;
    m->count_out = m->count_in + m->offset + (int32_t)m->steps;
    m->ticks = 1000u * (uint64_t)m->steps;
    m->big = ((int64_t)1 << 40) + m->steps;
    m->enabled_out = m->enable;
    m->mode_out = m->mode_in == MODE_OFF ? MODE_FAST : m->mode_in;
    snprintf(m->label_out, sizeof m->label_out, "%s#%ld", m->label_in, m->steps);
}

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    (void)instance;
    (void)loggingOn;
    (void)nCategories;
    (void)categories;
    return fmi3OK;
}

fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
    fmi3Boolean earlyReturnAllowed, const fmi3ValueReference requiredIntermediateVariables[],
    size_t nRequiredIntermediateVariables, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback intermediateUpdate) {
    Model *m;
    (void)resourcePath;
    (void)visible;
    (void)loggingOn;
    (void)earlyReturnAllowed;
    (void)requiredIntermediateVariables;
    (void)nRequiredIntermediateVariables;
    (void)intermediateUpdate;
    if (instanceName == NULL || instantiationToken == NULL || strcmp(instantiationToken, TOKEN))
        return NULL;
    if (eventModeUsed) return NULL;
    m = (Model *)calloc(1, sizeof(Model));
    if (m == NULL) return NULL;
    m->name = (char *)malloc(strlen(instanceName) + 1);
    if (m->name == NULL) {
        free(m);
        return NULL;
    }
    strcpy(m->name, instanceName);
    m->env = instanceEnvironment;
    m->log = logMessage;
    m->mode = INSTANTIATED;
    m->w[0] = 1.0;
    m->w[1] = 2.0;
    m->weights[0] = 0.5;
    m->weights[1] = 0.25;
    m->gain = 1.5f;
    m->offset = 3;
    m->enable = true;
    m->mode_in = MODE_OFF;
    strcpy(m->label_in, "b");
    return m;
}

void fmi3FreeInstance(fmi3Instance instance) {
    Model *m = (Model *)instance;
    if (m == NULL) return;
    free(m->name);
    free(m);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    Model *m = (Model *)instance;
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    if (m->mode != INSTANTIATED) return fail(m, "enterInitializationMode: wrong state");
    m->time = startTime;
    m->mode = INITIALIZATION;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    Model *m = (Model *)instance;
    if (m->mode != INITIALIZATION) return fail(m, "exitInitializationMode: wrong state");
    outputs(m);
    m->mode = STEP;
    return fmi3OK;
}

fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    return ((Model *)instance)->mode == STEP ? fmi3OK : fmi3Error;
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    ((Model *)instance)->mode = TERMINATED;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    return fail((Model *)instance, "reset: not supported");
}

static int configuring(const Model *m) { return m->mode == INSTANTIATED || m->mode == INITIALIZATION; }

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          fmi3Float64 values[], size_t nValues) {
    Model *m = (Model *)instance;
    size_t k, j = 0;
    for (k = 0; k < nvr; k++) {
        const double *from;
        size_t n;
        switch (vr[k]) {
        case VR_TIME: from = &m->time; n = 1; break;
        case VR_U: from = &m->u; n = 1; break;
        case VR_W: from = m->w; n = 2; break;
        case VR_Y: from = &m->y; n = 1; break;
        case VR_POS: from = m->pos; n = 3; break;
        case VR_WEIGHTS: from = m->weights; n = 2; break;
        default: return fail(m, "getFloat64: unknown value reference %u", vr[k]);
        }
        if (j + n > nValues) return fail(m, "getFloat64: expected room for more values");
        memcpy(values + j, from, n * sizeof(double));
        j += n;
    }
    return fmi3OK;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Float64 values[], size_t nValues) {
    Model *m = (Model *)instance;
    size_t k, j = 0;
    for (k = 0; k < nvr; k++) {
        double *to;
        size_t n;
        switch (vr[k]) {
        case VR_U: to = &m->u; n = 1; break;
        case VR_W: to = m->w; n = 2; break;
        case VR_WEIGHTS:
            if (!configuring(m)) return fail(m, "setFloat64: weights are fixed after initialization");
            to = m->weights;
            n = 2;
            break;
        default: return fail(m, "setFloat64: value reference %u cannot be set", vr[k]);
        }
        if (j + n > nValues) return fail(m, "setFloat64: expected more values");
        memcpy(to, values + j, n * sizeof(double));
        j += n;
    }
    return fmi3OK;
}

fmi3Status fmi3GetFloat32(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          fmi3Float32 values[], size_t nValues) {
    Model *m = (Model *)instance;
    if (nvr != nValues) return fail(m, "getFloat32: expected scalars");
    for (size_t k = 0; k < nvr; k++) {
        if (vr[k] != VR_GAIN) return fail(m, "getFloat32: unknown value reference %u", vr[k]);
        values[k] = m->gain;
    }
    return fmi3OK;
}

fmi3Status fmi3SetFloat32(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Float32 values[], size_t nValues) {
    Model *m = (Model *)instance;
    if (nvr != nValues) return fail(m, "setFloat32: expected scalars");
    for (size_t k = 0; k < nvr; k++) {
        if (vr[k] != VR_GAIN) return fail(m, "setFloat32: value reference %u cannot be set", vr[k]);
        if (!configuring(m)) return fail(m, "setFloat32: gain is fixed after initialization");
        m->gain = values[k];
    }
    return fmi3OK;
}

fmi3Status fmi3GetInt16(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                        fmi3Int16 values[], size_t nValues) {
    Model *m = (Model *)instance;
    if (nvr != nValues) return fail(m, "getInt16: expected scalars");
    for (size_t k = 0; k < nvr; k++) {
        if (vr[k] != VR_COUNT_IN) return fail(m, "getInt16: unknown value reference %u", vr[k]);
        values[k] = m->count_in;
    }
    return fmi3OK;
}

fmi3Status fmi3SetInt16(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                        const fmi3Int16 values[], size_t nValues) {
    Model *m = (Model *)instance;
    if (nvr != nValues) return fail(m, "setInt16: expected scalars");
    for (size_t k = 0; k < nvr; k++) {
        if (vr[k] != VR_COUNT_IN) return fail(m, "setInt16: value reference %u cannot be set", vr[k]);
        m->count_in = values[k];
    }
    return fmi3OK;
}

fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                        fmi3Int32 values[], size_t nValues) {
    Model *m = (Model *)instance;
    if (nvr != nValues) return fail(m, "getInt32: expected scalars");
    for (size_t k = 0; k < nvr; k++) {
        if (vr[k] == VR_COUNT_OUT) values[k] = m->count_out;
        else if (vr[k] == VR_OFFSET) values[k] = m->offset;
        else return fail(m, "getInt32: unknown value reference %u", vr[k]);
    }
    return fmi3OK;
}

fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                        const fmi3Int32 values[], size_t nValues) {
    Model *m = (Model *)instance;
    if (nvr != nValues) return fail(m, "setInt32: expected scalars");
    for (size_t k = 0; k < nvr; k++) {
        if (vr[k] != VR_OFFSET) return fail(m, "setInt32: value reference %u cannot be set", vr[k]);
        if (!configuring(m)) return fail(m, "setInt32: offset is fixed after initialization");
        m->offset = values[k];
    }
    return fmi3OK;
}

fmi3Status fmi3GetInt64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                        fmi3Int64 values[], size_t nValues) {
    Model *m = (Model *)instance;
    if (nvr != nValues) return fail(m, "getInt64: expected scalars");
    for (size_t k = 0; k < nvr; k++) {
        if (vr[k] == VR_BIG) values[k] = m->big;
        else if (vr[k] == VR_MODE_IN) values[k] = m->mode_in;
        else if (vr[k] == VR_MODE_OUT) values[k] = m->mode_out;
        else return fail(m, "getInt64: unknown value reference %u", vr[k]);
    }
    return fmi3OK;
}

fmi3Status fmi3SetInt64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                        const fmi3Int64 values[], size_t nValues) {
    Model *m = (Model *)instance;
    if (nvr != nValues) return fail(m, "setInt64: expected scalars");
    for (size_t k = 0; k < nvr; k++) {
        if (vr[k] != VR_MODE_IN) return fail(m, "setInt64: value reference %u cannot be set", vr[k]);
        if (values[k] < 1 || values[k] > 3)
            return fail(m, "mode_in: expected 1, 2 or 3, got %lld", (long long)values[k]);
        m->mode_in = values[k];
    }
    return fmi3OK;
}

fmi3Status fmi3GetUInt64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                         fmi3UInt64 values[], size_t nValues) {
    Model *m = (Model *)instance;
    if (nvr != nValues) return fail(m, "getUInt64: expected scalars");
    for (size_t k = 0; k < nvr; k++) {
        if (vr[k] != VR_TICKS) return fail(m, "getUInt64: unknown value reference %u", vr[k]);
        values[k] = m->ticks;
    }
    return fmi3OK;
}

fmi3Status fmi3SetUInt64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                         const fmi3UInt64 values[], size_t nValues) {
    (void)vr;
    (void)nvr;
    (void)values;
    (void)nValues;
    return fail((Model *)instance, "setUInt64: no UInt64 variable can be set");
}

fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          fmi3Boolean values[], size_t nValues) {
    Model *m = (Model *)instance;
    if (nvr != nValues) return fail(m, "getBoolean: expected scalars");
    for (size_t k = 0; k < nvr; k++) {
        if (vr[k] == VR_ENABLE) values[k] = m->enable;
        else if (vr[k] == VR_ENABLED_OUT) values[k] = m->enabled_out;
        else return fail(m, "getBoolean: unknown value reference %u", vr[k]);
    }
    return fmi3OK;
}

fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Boolean values[], size_t nValues) {
    Model *m = (Model *)instance;
    if (nvr != nValues) return fail(m, "setBoolean: expected scalars");
    for (size_t k = 0; k < nvr; k++) {
        if (vr[k] != VR_ENABLE) return fail(m, "setBoolean: value reference %u cannot be set", vr[k]);
        m->enable = values[k];
    }
    return fmi3OK;
}

fmi3Status fmi3GetString(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                         fmi3String values[], size_t nValues) {
    Model *m = (Model *)instance;
    if (nvr != nValues) return fail(m, "getString: expected scalars");
    for (size_t k = 0; k < nvr; k++) {
        if (vr[k] == VR_LABEL_IN) values[k] = m->label_in;
        else if (vr[k] == VR_LABEL_OUT) values[k] = m->label_out;
        else return fail(m, "getString: unknown value reference %u", vr[k]);
    }
    return fmi3OK;
}

fmi3Status fmi3SetString(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                         const fmi3String values[], size_t nValues) {
    Model *m = (Model *)instance;
    if (nvr != nValues) return fail(m, "setString: expected scalars");
    for (size_t k = 0; k < nvr; k++) {
        if (vr[k] != VR_LABEL_IN) return fail(m, "setString: value reference %u cannot be set", vr[k]);
        if (values[k] == NULL || strlen(values[k]) >= sizeof m->label_in)
            return fail(m, "setString: label_in: expected at most %zu bytes",
                        sizeof m->label_in - 1);
        strcpy(m->label_in, values[k]);
    }
    return fmi3OK;
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    Model *m = (Model *)instance;
    double t = currentCommunicationPoint, h = communicationStepSize;
    (void)noSetFMUStatePriorToCurrentPoint;
    *eventHandlingNeeded = false;
    *terminateSimulation = false;
    *earlyReturn = false;
    *lastSuccessfulTime = m->time;
    if (m->mode != STEP) return fail(m, "doStep: not initialized");
    if (fabs(t - m->time) > 1e-12 * (1.0 + fabs(t)))
        return fail(m, "Expected currentCommunicationPoint = %.16g but was %.16g", m->time, t);
    if (!(h > 0.0)) return fail(m, "doStep: expected a step size > 0, got %g", h);
    if (m->enable)
        m->y += (double)m->gain * (m->u + m->w[0] * m->weights[0] + m->w[1] * m->weights[1]) * h;
    m->steps += 1;
    outputs(m);
    m->time = t + h;
    *lastSuccessfulTime = m->time;
    return fmi3OK;
}

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *state) {
    Model *m = (Model *)instance;
    if (*state == NULL) *state = malloc(STATE_BYTES);
    if (*state == NULL) return fail(m, "getFMUState: out of memory");
    memcpy(*state, (const char *)m + STATE_OFFSET, STATE_BYTES);
    return fmi3OK;
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState state) {
    Model *m = (Model *)instance;
    if (state == NULL) return fail(m, "setFMUState: expected a state, got NULL");
    memcpy((char *)m + STATE_OFFSET, state, STATE_BYTES);
    return fmi3OK;
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *state) {
    (void)instance;
    free(*state);
    *state = NULL;
    return fmi3OK;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState state, size_t *size) {
    (void)instance;
    (void)state;
    *size = sizeof STATE_MAGIC + STATE_BYTES;
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState state,
                                 fmi3Byte serializedState[], size_t size) {
    Model *m = (Model *)instance;
    if (size != sizeof STATE_MAGIC + STATE_BYTES) return fail(m, "serializeFMUState: wrong size");
    memcpy(serializedState, STATE_MAGIC, sizeof STATE_MAGIC);
    memcpy(serializedState + sizeof STATE_MAGIC, state, STATE_BYTES);
    return fmi3OK;
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[],
                                   size_t size, fmi3FMUState *state) {
    Model *m = (Model *)instance;
    if (size != sizeof STATE_MAGIC + STATE_BYTES ||
        memcmp(serializedState, STATE_MAGIC, sizeof STATE_MAGIC) != 0)
        return fail(m, "deserializeFMUState: expected a typed3 state of %zu bytes, got %zu",
                    sizeof STATE_MAGIC + STATE_BYTES, size);
    if (*state == NULL) *state = malloc(STATE_BYTES);
    if (*state == NULL) return fail(m, "deserializeFMUState: out of memory");
    memcpy(*state, serializedState + sizeof STATE_MAGIC, STATE_BYTES);
    return fmi3OK;
}
