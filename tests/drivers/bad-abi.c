/* A module built against a future ABI: the loader must refuse it by name and version. */
#include "fesla-driver.h"

static const struct fesla_module module = {99, sizeof(struct fesla_module), "future",
                                           "claims ABI 99", 0, NULL};

__attribute__((visibility("default"))) const struct fesla_module *fesla_driver_entry(void)
{
    return &module;
}
