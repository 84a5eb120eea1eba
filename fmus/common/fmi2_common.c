/* The fmi2* functions that are the same for all our co-simulation FMUs, and the log helpers.
 * See fmi2_common.h for how an FMU plugs in (FmuBase first in its instance, FMU_MODEL). */
#include "fmi2_common.h"

#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static void vlog(FmuBase *b, fmi2Status status, const char *fmt, va_list ap) {
    char buf[512];
    if (b->cb.logger == NULL) return;
    vsnprintf(buf, sizeof buf, fmt, ap);
    b->cb.logger(b->cb.componentEnvironment, b->name, status,
                 status == fmi2OK ? "logAll" : "logStatusError", "%s", buf);
}

void fmu_log(FmuBase *b, fmi2Status status, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    vlog(b, status, fmt, ap);
    va_end(ap);
}

fmi2Status fmu_fail(FmuBase *b, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    vlog(b, fmi2Error, fmt, ap);
    va_end(ap);
    return fmi2Error;
}

fmi2Status fmu_fail_value(FmuBase *b, const char *fmt, const char *what, double value) {
    fmu_log(b, fmi2Error, fmt, what, value);
    return fmi2Error;
}

/* An error whose text is fixed here. */
static fmi2Status fail_fixed(FmuBase *b, const char *message) {
    return fmu_fail(b, "%s", message);
}

fmi2Status fmu_no_variables(FmuBase *b, size_t nvr, const char *message) {
    return nvr == 0 ? fmi2OK : fail_fixed(b, message);
}

int fmu_configuring(const FmuBase *b) {
    return b->mode == FMU_INSTANTIATED || b->mode == FMU_INIT;
}

fmi2Status fmu_get_model_integer(FmuBase *b, const fmi2ValueReference vr[], size_t nvr,
                                 fmi2Integer value[], fmi2ValueReference model_vr,
                                 fmi2Integer model) {
    size_t i;
    for (i = 0; i < nvr; i++) {
        if (vr[i] != model_vr)
            return fmu_fail_value(b, "%s %g", "getInteger: unknown value reference", vr[i]);
        value[i] = model;
    }
    return fmi2OK;
}

fmi2Status fmu_set_model_integer(FmuBase *b, const fmi2ValueReference vr[], size_t nvr,
                                 const fmi2Integer value[], fmi2ValueReference model_vr,
                                 fmi2Integer *model) {
    size_t i;
    for (i = 0; i < nvr; i++) {
        if (vr[i] != model_vr)
            return fmu_fail_value(b, "%s %g", "setInteger: unknown value reference", vr[i]);
        if (!fmu_configuring(b))
            return fail_fixed(b, "setInteger: model is fixed after initialization");
        *model = value[i];
    }
    return fmi2OK;
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    (void)nCategories;
    (void)categories;
    ((FmuBase *)c)->logging = loggingOn;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    FmuBase *b;
    (void)fmuResourceLocation;
    (void)visible;
    if (functions == NULL || instanceName == NULL) return NULL;
    if (fmuType != fmi2CoSimulation || fmuGUID == NULL || strcmp(fmuGUID, FMU_MODEL.guid) != 0) {
        if (functions->logger) {
            /* The logger gets the format "<name>: expected co-simulation and GUID %s" and the
             * GUID, as each FMU passed them before this code was shared. */
            char fmt[128];
            snprintf(fmt, sizeof fmt, "%s: expected co-simulation and GUID %%s", FMU_MODEL.name);
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error,
                              "logStatusError", fmt, FMU_MODEL.guid);
        }
        return NULL;
    }
    b = (FmuBase *)calloc(1, FMU_MODEL.instance_size);
    if (b == NULL) return NULL;
    b->name = (char *)malloc(strlen(instanceName) + 1);
    if (b->name == NULL) {
        free(b);
        return NULL;
    }
    strcpy(b->name, instanceName);
    b->cb = *functions;
    b->logging = loggingOn;
    b->mode = FMU_INSTANTIATED;
    FMU_MODEL.reset(b);
    return b;
}

void fmi2FreeInstance(fmi2Component c) {
    FmuBase *b = (FmuBase *)c;
    if (b == NULL) return;
    free(b->name);
    free(b);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined,
                               fmi2Real stopTime) {
    FmuBase *b = (FmuBase *)c;
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    b->time = b->start_time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    FmuBase *b = (FmuBase *)c;
    if (b->mode != FMU_INSTANTIATED) return fail_fixed(b, "enterInitializationMode: wrong state");
    b->mode = FMU_INIT;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    ((FmuBase *)c)->mode = FMU_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    FmuBase *b = (FmuBase *)c;
    FMU_MODEL.reset(b);
    b->mode = FMU_INSTANTIATED;
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[]) {
    if (FMU_MODEL.get_boolean) return FMU_MODEL.get_boolean((FmuBase *)c, vr, nvr, value);
    return fmu_no_variables((FmuBase *)c, nvr, "getBoolean: no Boolean variables");
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    if (FMU_MODEL.get_string) return FMU_MODEL.get_string((FmuBase *)c, vr, nvr, value);
    return fmu_no_variables((FmuBase *)c, nvr, "getString: no String variables");
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    if (FMU_MODEL.set_boolean) return FMU_MODEL.set_boolean((FmuBase *)c, vr, nvr, value);
    return fmu_no_variables((FmuBase *)c, nvr, "setBoolean: no Boolean variables");
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    if (FMU_MODEL.set_string) return FMU_MODEL.set_string((FmuBase *)c, vr, nvr, value);
    return fmu_no_variables((FmuBase *)c, nvr, "setString: no String variables");
}

/* FMU state: the instance from FmuBase.mode on (see fmi2_common.h). */
#define STATE_MAGIC "needle-twin-st1"     /* 15 characters and the terminating 0 */
#define STATE_GUID_BYTES 64               /* the GUID, 0-padded */
#define STATE_HEADER (16 + STATE_GUID_BYTES + 8)

static size_t state_offset(void) { return offsetof(FmuBase, mode); }
static size_t state_bytes(void) { return FMU_MODEL.instance_size - state_offset(); }

int fmu_finite(const double *values, size_t n, const char *what, char *why, size_t size) {
    size_t i;
    for (i = 0; i < n; i++) {
        if (!isfinite(values[i])) {
            snprintf(why, size, "%s[%zu] is %g", what, i, values[i]);
            return 0;
        }
    }
    return 1;
}

/* fmi2Error (logged, naming the call) unless the state's bytes keep the FMU's invariants. */
static fmi2Status check_state(FmuBase *b, const void *bytes, const char *call) {
    char why[256] = "";
    int mode, bad = 0;
    FmuBase *candidate = malloc(FMU_MODEL.instance_size);
    if (candidate == NULL) return fmu_fail(b, "%s: out of memory", call);
    memcpy(candidate, b, state_offset()); /* the importer's name, callbacks, logging */
    memcpy((char *)candidate + state_offset(), bytes, state_bytes());
    memcpy(&mode, &candidate->mode, sizeof mode);
    if (mode < (int)FMU_INSTANTIATED || mode > (int)FMU_ERROR) {
        snprintf(why, sizeof why, "mode %d is not one of 0 to %d", mode, (int)FMU_ERROR);
        bad = 1;
    } else if (!fmu_finite(&candidate->start_time, 1, "start_time", why, sizeof why) ||
               !fmu_finite(&candidate->time, 1, "time", why, sizeof why)) {
        bad = 1;
    } else if (FMU_MODEL.check_state != NULL) {
        bad = FMU_MODEL.check_state(candidate, why, sizeof why) != 0;
    }
    free(candidate);
    if (bad) return fmu_fail(b, "%s: the state breaks an invariant of %s: %s", call,
                             FMU_MODEL.name, why);
    return fmi2OK;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) {
    FmuBase *b = (FmuBase *)c;
    if (s == NULL) return fail_fixed(b, "getFMUstate: expected a place for the state, got NULL");
    if (*s == NULL) {
        *s = malloc(state_bytes());
        if (*s == NULL) return fail_fixed(b, "getFMUstate: out of memory");
    }
    memcpy(*s, (const char *)b + state_offset(), state_bytes());
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) {
    FmuBase *b = (FmuBase *)c;
    if (s == NULL) return fail_fixed(b, "setFMUstate: expected a state, got NULL");
    if (check_state(b, s, "setFMUstate") != fmi2OK) return fmi2Error;
    memcpy((char *)b + state_offset(), s, state_bytes());
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) {
    (void)c;
    if (s != NULL) {
        free(*s);
        *s = NULL;
    }
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size) {
    (void)c;
    (void)s;
    *size = STATE_HEADER + state_bytes();
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t size) {
    FmuBase *base = (FmuBase *)c;
    uint64_t n = state_bytes();
    if (s == NULL) return fail_fixed(base, "serializeFMUstate: expected a state, got NULL");
    if (size < STATE_HEADER + n)
        return fmu_fail(base, "serializeFMUstate: expected a buffer of %zu bytes, got %zu",
                        (size_t)(STATE_HEADER + n), size);
    memset(b, 0, STATE_HEADER);
    memcpy(b, STATE_MAGIC, sizeof STATE_MAGIC);
    strncpy((char *)b + 16, FMU_MODEL.guid, STATE_GUID_BYTES - 1);
    memcpy(b + 16 + STATE_GUID_BYTES, &n, 8);
    memcpy(b + STATE_HEADER, s, n);
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t size,
                                   fmi2FMUstate *s) {
    FmuBase *base = (FmuBase *)c;
    uint64_t n = 0;
    char guid[STATE_GUID_BYTES];
    if (size < STATE_HEADER || memcmp(b, STATE_MAGIC, sizeof STATE_MAGIC) != 0)
        return fmu_fail(base, "deSerializeFMUstate: expected a serialized %s state, got %zu "
                        "bytes without its header", FMU_MODEL.name, size);
    memcpy(guid, b + 16, STATE_GUID_BYTES);
    guid[STATE_GUID_BYTES - 1] = 0;
    memcpy(&n, b + 16 + STATE_GUID_BYTES, 8);
    if (strcmp(guid, FMU_MODEL.guid) != 0)
        return fmu_fail(base, "deSerializeFMUstate: expected a state of GUID %s, got one of %s",
                        FMU_MODEL.guid, guid);
    if (n != state_bytes() || size != STATE_HEADER + n)
        return fmu_fail(base, "deSerializeFMUstate: expected %zu state bytes, got %zu "
                        "(another build of %s?)", state_bytes(), size - STATE_HEADER,
                        FMU_MODEL.name);
    if (check_state(base, b + STATE_HEADER, "deSerializeFMUstate") != fmi2OK) return fmi2Error;
    if (*s == NULL) {
        *s = malloc(n);
        if (*s == NULL) return fail_fixed(base, "deSerializeFMUstate: out of memory");
    }
    memcpy(*s, b + STATE_HEADER, n);
    return fmi2OK;
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vu[], size_t nu,
                                        const fmi2ValueReference vk[], size_t nk,
                                        const fmi2Real dvk[], fmi2Real dvu[]) {
    (void)vu;
    (void)nu;
    (void)vk;
    (void)nk;
    (void)dvk;
    (void)dvu;
    return fail_fixed((FmuBase *)c, "getDirectionalDerivative: not supported");
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return fail_fixed((FmuBase *)c, "setRealInputDerivatives: not supported");
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return fail_fixed((FmuBase *)c, "getRealOutputDerivatives: not supported");
}
fmi2Status fmi2CancelStep(fmi2Component c) {
    return fail_fixed((FmuBase *)c, "cancelStep: not supported (doStep is synchronous)");
}
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)c;
    (void)s;
    (void)value;
    return fmi2Discard;
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    if (s == fmi2LastSuccessfulTime) {
        *value = ((FmuBase *)c)->time;
        return fmi2OK;
    }
    return fmi2Discard;
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)c;
    (void)s;
    (void)value;
    return fmi2Discard;
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    (void)c;
    (void)s;
    (void)value;
    return fmi2Discard;
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)c;
    (void)s;
    (void)value;
    return fmi2Discard;
}
