/* auth.c — key files and the ZAP handler. */
#include "auth.h"

#include "log.h"

#include <ctype.h>
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <zmq.h>

const char *role_name(int role) { return role == ROLE_OPERATOR ? "operator" : "observer"; }

static int read_first_line(const char *path, char *buf, size_t n, char *err, size_t en)
{
    FILE *f = fopen(path, "r");
    if (!f) {
        snprintf(err, en, "[daemon] server_key: cannot open %s: %s", path, strerror(errno));
        return -1;
    }
    if (!fgets(buf, (int)n, f))
        buf[0] = 0;
    fclose(f);
    buf[strcspn(buf, "\r\n")] = 0;
    return 0;
}

int auth_load(struct auth *a, const char *server_key_file, const char *clients_file, char *err,
              size_t n)
{
    memset(a, 0, sizeof *a);
    if (!zmq_has("curve")) {
        snprintf(err, n, "[daemon] auth: this libzmq was built without CURVE");
        return -1;
    }
    char line[256];
    if (read_first_line(server_key_file, line, sizeof line, err, n))
        return -1;
    char *k = line;
    while (isspace((unsigned char)*k))
        k++;
    unsigned char raw[32];
    if (strlen(k) != 40 || !zmq_z85_decode(raw, k)) {
        snprintf(err, n, "[daemon] server_key: %s: the first line must be a 40-character Z85 key",
                 server_key_file);
        return -1;
    }
    memcpy(a->server_secret, k, 41);
    if (zmq_curve_public(a->server_public, a->server_secret)) {
        snprintf(err, n, "[daemon] server_key: %s: not a usable secret key", server_key_file);
        return -1;
    }
    FILE *f = fopen(clients_file, "r");
    if (!f) {
        snprintf(err, n, "[daemon] clients: cannot open %s: %s", clients_file, strerror(errno));
        return -1;
    }
    int ln = 0;
    while (fgets(line, sizeof line, f)) {
        ln++;
        char *s = line;
        while (isspace((unsigned char)*s))
            s++;
        if (!*s || *s == '#')
            continue;
        char key[64] = "", role[32] = "";
        if (sscanf(s, "%63s %31s", key, role) != 2 || strlen(key) != 40 ||
            !zmq_z85_decode(raw, key) || (strcmp(role, "observer") && strcmp(role, "operator"))) {
            snprintf(err, n, "[daemon] clients: %s:%d: expected Z85-PUBLIC-KEY observer|operator",
                     clients_file, ln);
            fclose(f);
            auth_free(a);
            return -1;
        }
        struct auth_key *nk = realloc(a->keys, (a->n + 1) * sizeof *nk);
        if (!nk) {
            fclose(f);
            auth_free(a);
            snprintf(err, n, "out of memory");
            return -1;
        }
        a->keys = nk;
        memcpy(a->keys[a->n].pub, raw, 32);
        a->keys[a->n].role = strcmp(role, "operator") ? ROLE_OBSERVER : ROLE_OPERATOR;
        a->n++;
    }
    fclose(f);
    log_info("auth: CURVE, %zu client key%s, server public key %s", a->n, a->n == 1 ? "" : "s",
             a->server_public);
    return 0;
}

void auth_free(struct auth *a)
{
    free(a->keys);
    a->keys = NULL;
    a->n = 0;
}

/* ZAP/1.0: version, request id, domain, address, identity, mechanism, credentials... */
void auth_handle(struct auth *a, void *zap)
{
    zmq_msg_t part[8];
    int np = 0, more = 1;
    while (more && np < 8) {
        zmq_msg_init(&part[np]);
        if (zmq_msg_recv(&part[np], zap, ZMQ_DONTWAIT) < 0) {
            zmq_msg_close(&part[np]);
            break;
        }
        more = zmq_msg_more(&part[np]);
        np++;
    }
    while (more) { /* a malformed request: drain it */
        zmq_msg_t x;
        zmq_msg_init(&x);
        if (zmq_msg_recv(&x, zap, ZMQ_DONTWAIT) < 0)
            more = 0;
        else
            more = zmq_msg_more(&x);
        zmq_msg_close(&x);
    }
    const char *status = "400", *text = "unknown key";
    const char *user = "";
    char addr[64] = "?";
    if (np >= 7 && zmq_msg_size(&part[5]) == 5 && !memcmp(zmq_msg_data(&part[5]), "CURVE", 5) &&
        zmq_msg_size(&part[6]) == 32) {
        size_t al = zmq_msg_size(&part[3]) < sizeof addr - 1 ? zmq_msg_size(&part[3]) : sizeof addr - 1;
        memcpy(addr, zmq_msg_data(&part[3]), al);
        addr[al] = 0;
        for (size_t i = 0; i < a->n; i++)
            if (!memcmp(a->keys[i].pub, zmq_msg_data(&part[6]), 32)) {
                status = "200", text = "OK", user = role_name(a->keys[i].role);
                break;
            }
    } else {
        text = "CURVE required";
    }
    if (np >= 1) { /* REP must answer whatever it received */
        char z85[41] = "";
        if (np >= 7 && zmq_msg_size(&part[6]) == 32)
            zmq_z85_encode(z85, zmq_msg_data(&part[6]), 32);
        if (*status == '2') {
            a->admitted++;
            log_info("auth: %s admitted as %s (%s)", addr, user, z85);
        } else {
            a->refused++;
            log_warn("auth: %s refused: %s (%s)", addr, text, z85[0] ? z85 : "no key");
        }
        zmq_send(zap, "1.0", 3, ZMQ_SNDMORE);
        zmq_send(zap, np >= 2 ? zmq_msg_data(&part[1]) : "", np >= 2 ? zmq_msg_size(&part[1]) : 0,
                 ZMQ_SNDMORE);
        zmq_send(zap, status, 3, ZMQ_SNDMORE);
        zmq_send(zap, text, strlen(text), ZMQ_SNDMORE);
        zmq_send(zap, user, strlen(user), ZMQ_SNDMORE);
        zmq_send(zap, "", 0, 0);
    }
    for (int i = 0; i < np; i++)
        zmq_msg_close(&part[i]);
}
