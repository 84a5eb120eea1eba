/* The fmi2* functions that are the same for all our co-simulation FMUs, and the log helpers.
 * See fmi2_common.h for how an FMU plugs in (FmuBase first in its instance, FMU_MODEL). */
#include "fmi2_common.h"

#include <stdarg.h>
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
    (void)vr;
    (void)value;
    return fmu_no_variables((FmuBase *)c, nvr, "getBoolean: no Boolean variables");
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    (void)vr;
    (void)value;
    return fmu_no_variables((FmuBase *)c, nvr, "getString: no String variables");
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    (void)vr;
    (void)value;
    return fmu_no_variables((FmuBase *)c, nvr, "setBoolean: no Boolean variables");
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    (void)vr;
    (void)value;
    return fmu_no_variables((FmuBase *)c, nvr, "setString: no String variables");
}

/* Not supported (capability flags are false in every modelDescription.xml). */
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) {
    (void)s;
    return fail_fixed((FmuBase *)c, "getFMUstate: not supported");
}
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) {
    (void)s;
    return fail_fixed((FmuBase *)c, "setFMUstate: not supported");
}
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) {
    (void)s;
    return fail_fixed((FmuBase *)c, "freeFMUstate: not supported");
}
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size) {
    (void)s;
    (void)size;
    return fail_fixed((FmuBase *)c, "serializedFMUstateSize: not supported");
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t size) {
    (void)s;
    (void)b;
    (void)size;
    return fail_fixed((FmuBase *)c, "serializeFMUstate: not supported");
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t size,
                                   fmi2FMUstate *s) {
    (void)b;
    (void)size;
    (void)s;
    return fail_fixed((FmuBase *)c, "deSerializeFMUstate: not supported");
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
