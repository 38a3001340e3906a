/* params.h — per-embryo protocols: parameters and file-name templates (client/params.c), used
 * by feslactl's `protocol run --set NAME=VALUE`. Not installed. */
#ifndef FESLA_PARAMS_H
#define FESLA_PARAMS_H

#include <jansson.h>
#include <stddef.h>

struct params_builtin {
    char date[16]; /* YYYY-MM-DD */
    char time[16]; /* HHMMSS */
    long n;        /* the counter {n} */
};

/* The parameters' values: each declared default, overridden by NAME=VALUE strings (typed like
 * the default; "anchor" as pixel:U,V or stage:X,Y,Z). NULL with err naming the parameter. */
json_t *params_values(json_t *doc, int nset, char **set, char *err, size_t n);
/* A copy of the protocol with "{NAME}" expanded in its steps and "parameters" removed. */
json_t *params_expand(json_t *doc, json_t *vals, const struct params_builtin *b, char *err, size_t n);
/* Whether the steps (or the values) use the counter {n}. */
int params_use_counter(json_t *doc, json_t *vals);

#endif
