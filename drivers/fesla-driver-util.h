/* fesla-driver-util.h — helpers every module links (drivers/options.c): option parsing that
 * rejects unknown keys and bad values by name, and error formatting. Not part of the ABI:
 * each module carries its own copy. */
#ifndef FESLA_DRIVER_UTIL_H
#define FESLA_DRIVER_UTIL_H

#include "fesla-driver.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Fill `out` from opts per spec: defaults first, then every given key; an unknown key, a value
 * that does not parse or lies outside [min, max] fails with FESLA_E_INVALID and a message
 * "DEVICE: KEY: PROBLEM (got VALUE)". */
int fesla_options_parse(const struct fesla_option_spec *spec, const struct fesla_options *opts,
                        void *out, const char *device, struct fesla_derr *err);

/* The pulse picker as every gate driver describes it to the planner: a divider on the seed
 * laser, and the delay from its gate input to the first pulse that follows it. `type` has
 * double seed_hz, int64_t division, double delay_s. */
#define FESLA_PICKER_OPTIONS(type)                                                                 \
    {"seed_hz", FESLA_OPT_DOUBLE, offsetof(type, seed_hz), "80e6", 1, 1e10, NULL,                \
     "the seed oscillator's repetition rate"},                                                     \
    {"division", FESLA_OPT_INT, offsetof(type, division), "5000", 1, 1e9, NULL,                  \
     "the picker passes every division-th seed pulse"},                                            \
    {"delay_s", FESLA_OPT_DOUBLE, offsetof(type, delay_s), "5e-6", 0, 0.1, NULL,                 \
     "from the gate (or enable) to the first pulse it affects"}

/* Set err (if not NULL) and return code. */
int fesla_fail(struct fesla_derr *err, int code, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));

/* CLOCK_MONOTONIC in nanoseconds: the clock every time in the ABI is on. */
int64_t fesla_now_ns(void);

const char *fesla_status_name(int code);
const char *fesla_kind_name(uint32_t kind);

#ifdef __cplusplus
}
#endif
#endif
