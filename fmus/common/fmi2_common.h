/* Shared scaffolding of our FMI 2.0 co-simulation FMUs (needle, torsion, transmission).
 *
 * Each FMU's instance struct embeds an FmuBase as its FIRST member, so the fmi2Component the
 * importer passes around points at both:
 *
 *     typedef struct { FmuBase base; ...model state... } Torsion;
 *
 * and defines one FmuModel descriptor, FMU_MODEL, that tells fmi2_common.c its name, GUID,
 * instance size and how to reset the model. fmi2_common.c then implements every fmi2* function
 * that is the same for all of them (instantiate/free, setup, enter initialization, terminate,
 * reset, the Boolean and String accessors, the status queries, the FMU state and the stubs of
 * the unsupported capabilities); the FMU's own file keeps fmi2ExitInitializationMode,
 * fmi2GetReal/SetReal, fmi2GetInteger/SetInteger and fmi2DoStep, and may give FMU_MODEL its own
 * Boolean and String accessors.
 *
 * FMU state (canGetAndSetFMUstate, canSerializeFMUstate): the state is a copy of the instance
 * struct from FmuBase.mode to its end, so an instance struct must hold plain values only (no
 * pointers; strings in fixed char arrays). fmi2SerializeFMUstate writes a header (magic, the
 * GUID, the byte count) before those bytes; fmi2DeSerializeFMUstate refuses a state of another
 * FMU, GUID or size with a logged reason. Before a state is taken (fmi2SetFMUstate,
 * fmi2DeSerializeFMUstate), its FmuBase part is checked (mode in range, finite times) and so is
 * the rest by FMU_MODEL.check_state where the FMU gives one; a state that fails is refused with
 * fmi2Error and a logged reason. These checks catch a forged or damaged state that breaks an
 * invariant the FMU divides by or indexes with; they cannot tell a forged state that keeps them
 * from a real one.
 *
 * twin/fmu/build.py compiles this folder's *.c into every FMU (with -I on this folder) and ships
 * its sources in the FMU's sources/ folder, so a source FMU stays self-contained.
 */
#ifndef FMI2_COMMON_H
#define FMI2_COMMON_H

#include <stddef.h>

#include "fmi2Functions.h"

typedef enum { FMU_INSTANTIATED, FMU_INIT, FMU_STEP, FMU_TERMINATED, FMU_ERROR } FmuMode;

/* The part of an instance every FMU has; the first member of its instance struct. */
typedef struct {
    char *name;               /* instance name, owned */
    fmi2CallbackFunctions cb; /* copy of the importer's callbacks (logger may be NULL) */
    fmi2Boolean logging;      /* as set by fmi2Instantiate / fmi2SetDebugLogging */
    FmuMode mode;
    double start_time; /* startTime of fmi2SetupExperiment */
    double time;       /* last successful communication point (fmi2LastSuccessfulTime) */
} FmuBase;

/* What fmi2_common.c needs to know about the FMU it is linked into. */
typedef struct {
    const char *name;     /* short name for messages before an instance exists, e.g. "torsion" */
    const char *guid;     /* must equal modelDescription.xml's guid */
    size_t instance_size; /* sizeof the instance struct (FmuBase first) */
    /* Start values into a zeroed (fmi2Instantiate) or used (fmi2Reset) instance; the mode is
     * FMU_INSTANTIATED before (fmi2Instantiate) or after (fmi2Reset) the call. */
    void (*reset)(FmuBase *base);
    /* Optional (NULL: the FMU has no variables of the type, nvr must be 0): */
    fmi2Status (*get_boolean)(FmuBase *base, const fmi2ValueReference vr[], size_t nvr,
                              fmi2Boolean value[]);
    fmi2Status (*set_boolean)(FmuBase *base, const fmi2ValueReference vr[], size_t nvr,
                              const fmi2Boolean value[]);
    fmi2Status (*get_string)(FmuBase *base, const fmi2ValueReference vr[], size_t nvr,
                             fmi2String value[]);
    fmi2Status (*set_string)(FmuBase *base, const fmi2ValueReference vr[], size_t nvr,
                             const fmi2String value[]);
    /* Optional: whether a state about to be set (fmi2SetFMUstate, fmi2DeSerializeFMUstate)
     * keeps the model's invariants (counts >= 1, enums in range, finite numbers). ``state`` is
     * a whole instance: the importer's instance with the state's bytes in place. Returns 0 when
     * it does; otherwise nonzero, with the reason in ``why`` (at most ``size`` bytes). */
    int (*check_state)(const FmuBase *state, char *why, size_t size);
} FmuModel;

/* Defined by each FMU's own source file. */
extern const FmuModel FMU_MODEL;

/* printf-style message to the importer's logger (nothing when it has none), category "logAll"
 * for fmi2OK and "logStatusError" otherwise; at most 511 characters. */
void fmu_log(FmuBase *base, fmi2Status status, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));

/* Logs the printf-style message as an fmi2Error and returns fmi2Error. */
fmi2Status fmu_fail(FmuBase *base, const char *fmt, ...) __attribute__((format(printf, 2, 3)));

/* fmu_fail(base, fmt, what, value): fmt has one %s (what) and one double conversion (value). */
fmi2Status fmu_fail_value(FmuBase *base, const char *fmt, const char *what, double value);

/* For an accessor of a type the FMU has no variables of: fmi2OK for nvr == 0, else fails with
 * "<message>". */
fmi2Status fmu_no_variables(FmuBase *base, size_t nvr, const char *message);

/* fmi2GetInteger / fmi2SetInteger of an FMU whose only Integer (Enumeration) variable is the
 * model selector at value reference vr; it can be set only before initialization ends. */
fmi2Status fmu_get_model_integer(FmuBase *base, const fmi2ValueReference vr[], size_t nvr,
                                 fmi2Integer value[], fmi2ValueReference model_vr,
                                 fmi2Integer model);
fmi2Status fmu_set_model_integer(FmuBase *base, const fmi2ValueReference vr[], size_t nvr,
                                 const fmi2Integer value[], fmi2ValueReference model_vr,
                                 fmi2Integer *model);

/* For check_state: 1 when all n values are finite; else 0, with "<what>[i] is <value>" in why. */
int fmu_finite(const double *values, size_t n, const char *what, char *why, size_t size);

/* Whether parameters may still be set: instantiated or in initialization mode. */
int fmu_configuring(const FmuBase *base);

#endif /* FMI2_COMMON_H */
