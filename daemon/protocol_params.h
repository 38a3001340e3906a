/* protocol_params.h — a protocol's parameters and file-name templates, expanded by the daemon
 * (protocol_params.c, for protocol.c): one protocol file serves every embryo.
 *
 * A protocol may declare "parameters": {NAME: {"default": V, "help": S}}; protocol.run's
 * `params` {NAME: V} override the defaults. In the steps, a string that is exactly "{NAME}"
 * becomes the value with its type (a number, an anchor object, ...); inside a longer string
 * {NAME} becomes its text, and "{{" is a literal "{". A value may itself be a template. Built
 * in: {date} (YYYY-MM-DD), {time} (HHMMSS), {n}: the first number from 1 whose files (the
 * acquire steps' paths) do not exist yet. Anchor values are objects or the strings
 * "pixel:U,V" and "stage:X,Y,Z", either with "@A" for the embryo's angle A (angle_deg).
 * Control thread.
 */
#ifndef FESLAD_PROTOCOL_PARAMS_H
#define FESLAD_PROTOCOL_PARAMS_H

#include "request.h"

#include <jansson.h>

/* 1 if an acquire step with these arguments would find its file taken, 0 if not. */
typedef int (*protocol_taken_fn)(void *ctx, json_t *acquire_args);

/* The document with parameters expanded and "parameters" left out (a new reference), or
 * NULL after replying invalid_argument naming the field and quoting the value. */
json_t *protocol_expand(const struct request *r, json_t *doc, json_t *params,
                        protocol_taken_fn taken, void *ctx);

#endif
