/* Torsion between needle base and tip: FMI 2.0 co-simulation FMU.
 *
 * model rigid (item value 0): tip = base. model deadband (1; static symmetric deadband, seed
 * section 2.3.2, Fig 2.17): Coulomb-friction backlash of width 2C with memory: the tip stays
 * until |base - tip| exceeds C, then is dragged at distance C,
 * tip = min(max(tip, base - C), base + C). Evaluated at the end of each communication step with
 * the input held; the tip starts at the base angle.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#define GUID "{0c6e2a5d-91f4-4d8b-8e3a-2f7b6c1d4e02}"
#define DEG2RAD 0.017453292519943295

enum { VR_BASE = 0, VR_TIP = 1, VR_DEADBAND = 2, N_REAL = 3 };
enum { VR_MODEL = 3 }; /* Enumeration TorsionModel, via fmi2Set/GetInteger: 0 rigid, 1 deadband */

typedef enum { M_INSTANTIATED, M_INIT, M_STEP, M_TERMINATED } Mode;

typedef struct {
    char *name;
    fmi2CallbackFunctions cb;
    fmi2Boolean logging;
    Mode mode;
    fmi2Real r[N_REAL];
    fmi2Integer model;
    double time;
} Torsion;

static void logf_(Torsion *n, fmi2Status status, const char *fmt, ...) {
    char buf[512];
    va_list ap;
    if (n->cb.logger == NULL) return;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    n->cb.logger(n->cb.componentEnvironment, n->name, status,
                 status == fmi2OK ? "logAll" : "logStatusError", "%s", buf);
}

static fmi2Status fail(Torsion *n, const char *fmt, const char *what, double value) {
    logf_(n, fmi2Error, fmt, what, value);
    return fmi2Error;
}

static void set_defaults(Torsion *n) {
    memset(n->r, 0, sizeof n->r);
    n->r[VR_DEADBAND] = 30.0;
    n->model = 0;
    n->time = 0.0;
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    (void)nCategories;
    (void)categories;
    ((Torsion *)c)->logging = loggingOn;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    Torsion *n;
    (void)fmuResourceLocation;
    (void)visible;
    if (functions == NULL || instanceName == NULL) return NULL;
    if (fmuType != fmi2CoSimulation || fmuGUID == NULL || strcmp(fmuGUID, GUID) != 0) {
        if (functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error,
                              "logStatusError", "torsion: expected co-simulation and GUID %s",
                              GUID);
        return NULL;
    }
    n = (Torsion *)calloc(1, sizeof(Torsion));
    if (n == NULL) return NULL;
    n->name = (char *)malloc(strlen(instanceName) + 1);
    if (n->name == NULL) {
        free(n);
        return NULL;
    }
    strcpy(n->name, instanceName);
    n->cb = *functions;
    n->logging = loggingOn;
    n->mode = M_INSTANTIATED;
    set_defaults(n);
    return n;
}

void fmi2FreeInstance(fmi2Component c) {
    Torsion *n = (Torsion *)c;
    if (n == NULL) return;
    free(n->name);
    free(n);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined,
                               fmi2Real stopTime) {
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    ((Torsion *)c)->time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    Torsion *n = (Torsion *)c;
    if (n->mode != M_INSTANTIATED) return fail(n, "%s%g", "enterInitializationMode: wrong state", 0);
    n->mode = M_INIT;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Torsion *n = (Torsion *)c;
    if (n->mode != M_INIT) return fail(n, "%s%g", "exitInitializationMode: wrong state", 0);
    if (n->model != 0 && n->model != 1)
        return fail(n, "%s, got %g", "model: expected 0 (rigid) or 1 (deadband)", n->model);
    if (!(n->r[VR_DEADBAND] >= 0.0))
        return fail(n, "%s, got %g", "deadband_deg: expected >= 0", n->r[VR_DEADBAND]);
    n->r[VR_TIP] = n->r[VR_BASE];
    n->mode = M_STEP;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    ((Torsion *)c)->mode = M_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    Torsion *n = (Torsion *)c;
    set_defaults(n);
    n->mode = M_INSTANTIATED;
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    Torsion *n = (Torsion *)c;
    size_t i;
    /* Before the first step the tip sits at the base angle. */
    if (n->mode == M_INSTANTIATED || n->mode == M_INIT) n->r[VR_TIP] = n->r[VR_BASE];
    for (i = 0; i < nvr; i++) {
        if (vr[i] >= N_REAL) return fail(n, "%s %g", "getReal: unknown value reference", vr[i]);
        value[i] = n->r[vr[i]];
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    Torsion *n = (Torsion *)c;
    size_t i;
    for (i = 0; i < nvr; i++) {
        if (vr[i] != VR_MODEL) return fail(n, "%s %g", "getInteger: unknown value reference", vr[i]);
        value[i] = n->model;
    }
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[]) {
    (void)vr;
    (void)value;
    return nvr == 0 ? fmi2OK : fail((Torsion *)c, "%s%g", "getBoolean: no Boolean variables", 0);
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    (void)vr;
    (void)value;
    return nvr == 0 ? fmi2OK : fail((Torsion *)c, "%s%g", "getString: no String variables", 0);
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    Torsion *n = (Torsion *)c;
    int configuring = n->mode == M_INSTANTIATED || n->mode == M_INIT;
    size_t i;
    for (i = 0; i < nvr; i++) {
        fmi2ValueReference r = vr[i];
        if (r >= N_REAL || r == VR_TIP)
            return fail(n, "%s %g", "setReal: not an input or parameter: value reference", r);
        if (r == VR_DEADBAND && !configuring)
            return fail(n, "%s %g", "setReal: fixed parameter after initialization, vr", r);
        n->r[r] = value[i];
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    Torsion *n = (Torsion *)c;
    size_t i;
    for (i = 0; i < nvr; i++) {
        if (vr[i] != VR_MODEL) return fail(n, "%s %g", "setInteger: unknown value reference", vr[i]);
        if (n->mode != M_INSTANTIATED && n->mode != M_INIT)
            return fail(n, "%s%g", "setInteger: model is fixed after initialization", 0);
        n->model = value[i];
    }
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    (void)vr;
    (void)value;
    return nvr == 0 ? fmi2OK : fail((Torsion *)c, "%s%g", "setBoolean: no Boolean variables", 0);
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    (void)vr;
    (void)value;
    return nvr == 0 ? fmi2OK : fail((Torsion *)c, "%s%g", "setString: no String variables", 0);
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    Torsion *n = (Torsion *)c;
    double base, half, tip;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (n->mode != M_STEP) return fail(n, "%s%g", "doStep: not initialized", 0);
    if (!(communicationStepSize > 0.0))
        return fail(n, "%s, got %g", "doStep: expected a step size > 0", communicationStepSize);
    base = n->r[VR_BASE];
    if (n->model == 0) {
        tip = base;
    } else {
        half = 0.5 * n->r[VR_DEADBAND] * DEG2RAD;
        tip = n->r[VR_TIP];
        if (tip < base - half) tip = base - half;
        if (tip > base + half) tip = base + half;
    }
    n->r[VR_TIP] = tip;
    n->time = currentCommunicationPoint + communicationStepSize;
    return fmi2OK;
}

/* Not supported (capability flags are false in modelDescription.xml). */
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) {
    (void)s;
    return fail((Torsion *)c, "%s%g", "getFMUstate: not supported", 0);
}
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) {
    (void)s;
    return fail((Torsion *)c, "%s%g", "setFMUstate: not supported", 0);
}
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) {
    (void)s;
    return fail((Torsion *)c, "%s%g", "freeFMUstate: not supported", 0);
}
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size) {
    (void)s;
    (void)size;
    return fail((Torsion *)c, "%s%g", "serializedFMUstateSize: not supported", 0);
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t size) {
    (void)s;
    (void)b;
    (void)size;
    return fail((Torsion *)c, "%s%g", "serializeFMUstate: not supported", 0);
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t size,
                                   fmi2FMUstate *s) {
    (void)b;
    (void)size;
    (void)s;
    return fail((Torsion *)c, "%s%g", "deSerializeFMUstate: not supported", 0);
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
    return fail((Torsion *)c, "%s%g", "getDirectionalDerivative: not supported", 0);
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return fail((Torsion *)c, "%s%g", "setRealInputDerivatives: not supported", 0);
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return fail((Torsion *)c, "%s%g", "getRealOutputDerivatives: not supported", 0);
}
fmi2Status fmi2CancelStep(fmi2Component c) {
    return fail((Torsion *)c, "%s%g", "cancelStep: not supported (doStep is synchronous)", 0);
}
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)c;
    (void)s;
    (void)value;
    return fmi2Discard;
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    Torsion *n = (Torsion *)c;
    if (s == fmi2LastSuccessfulTime) {
        *value = n->time;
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
