/* auth.h — CURVE keys and the ZAP handler (DESIGN §7).
 *
 * With [daemon] auth = curve the server's secret key comes from server_key (first line, Z85)
 * and the admitted clients from `clients` (lines "Z85-PUBLIC-KEY ROLE", # comments). libzmq
 * asks the ZAP handler about every connecting client; it answers 200 with the role as the
 * user id for listed keys and 400 for everyone else. The handler's socket is bound before any
 * other socket, so no connection is ever accepted without it.
 */
#ifndef FESLAD_AUTH_H
#define FESLAD_AUTH_H

#include <stddef.h>

enum role { ROLE_OBSERVER = 1, ROLE_OPERATOR = 2 };

struct auth_key {
    unsigned char pub[32];
    int role;
};

struct auth {
    char server_secret[41];
    char server_public[41];
    struct auth_key *keys;
    size_t n;
    unsigned long admitted, refused;
};

int auth_load(struct auth *a, const char *server_key_file, const char *clients_file, char *err,
              size_t n);
void auth_free(struct auth *a);
/* Answer one ZAP request waiting on the handler's socket. */
void auth_handle(struct auth *a, void *zap_socket);
const char *role_name(int role);

#endif
