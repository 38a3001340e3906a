/* gcs-emu — a PI GCS 2.0 controller (E-727 with a P-545) on a pseudo-terminal or loopback TCP.
 *
 * It speaks what the pi-gcs driver speaks, with the controller's rules: commands end in LF, no
 * acknowledgement (ERR? reads and clears the error), multi-line replies end every line but the
 * last with space+LF, an unknown query gets no reply at all, single-byte commands #5 #7 #9 #24.
 * Behind it the three axes are a true stage (drivers/sim/truth.c, the sim stage's physics:
 * its own frequency, damping, gain, fractional delay, second resonance and coupling, with
 * sensor noise on what the controller reports) at 20 kHz in simulated real time (advanced
 * whenever a byte arrives); waves run from the generators' tables one point per servo cycle,
 * drive the trigger output on their TWS points, and feed the data recorder.
 *
 *   gcs-emu --pty | --tcp PORT [--log FILE] [--garble-after N] [--hang-after N [--hang-count M]]
 *           [--error-on CMD=CODE] [--close-after S] [--after CMD] [--noise SEED P]
 *           [--stage KEY=VALUE[,KEY=VALUE...]]
 *           (SIGUSR1 drops the connection now, once)
 *
 * --pty prints "PTY /dev/pts/N", --tcp prints "TCP PORT" (0 picks one), then it serves until
 * killed. Faults: every reply after the N-th is garbled; no reply at all after the N-th command
 * (for good, or for M commands and then it answers again: a stall); CMD sets CODE when it runs;
 * the connection closes S seconds after it was made (an unplugged controller). --after CMD
 * counts all of these from the first CMD (e.g. WGO: the controller fails while a wave runs)
 * instead of from the connection. --noise corrupts each reply with probability P (random
 * bytes, cut short, doubled), reproducibly from SEED. --log writes one line per finished wave:
 * samples, gated samples (output 1, the picker), the pulses the picker would have passed
 * (16 kHz from the start, 5 us gate delay), stopped or not, and the samples outputs 2 and 3
 * were high (e.g. a shutter's gate input). --stage sets the true stage with the sim stage's
 * keys (preset, f_x_hz, zeta_x, gain_x, delay_x_us, ..., mode2_*, coupling_xy; noise_um,
 * default 0.001): by default the same `offset` stage as `feslad --sim` (docs/drivers.md).
 */
#include "emu.h"
#include "fesla-driver-util.h"
#include "truth.h"

#include <errno.h>
#include <stdarg.h>
#include <fcntl.h>
#include <math.h>
#include <netinet/in.h>
#include <poll.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#define RATE 20000.0
#define TABLE_MAX 262144
#define REC_MAX 262144

static struct sim_phys phys;
static double target[3], noise_um = 0.001;
static uint64_t rng = 0x5eed;
static int servo[3] = {0, 0, 0};
static int error_code;
static int64_t t0_ns, tick;              /* ticks computed so far */
static double *table[4];                 /* wave tables 1..3 */
static size_t tlen[4];
static int gen_table[4] = {0, 1, 2, 3};  /* WSL */
static int running;                      /* wave generators 1..3 running together */
static int64_t wave_start;               /* tick */
static size_t wave_len;
static uint8_t *trig;                    /* TWS points: bit k for output k+1 */
static size_t trig_cap;
static int dio_level;
static int rtr = 1;
static double (*rec)[3];
static size_t nrec;
static int stopped_wave;
static FILE *logf_;
static long garble_after = -1, hang_after = -1, hang_count = -1, replies, commands;
static char error_cmd[32];
static int error_value;
static double close_after;
static char after_cmd[32]; /* faults count from the first of these (empty: from the start) */
static int armed = 1;      /* counting faults */
static int64_t armed_ns;

#define now_ns emu_now_ns

/* Silent for this command: after the --hang-after-th, for --hang-count of them (or for good). */
static int hanging(void)
{
    return hang_after >= 0 && commands > hang_after && (hang_count < 0 || commands <= hang_after + hang_count);
}

static void log_wave(void)
{
    if (!logf_)
        return;
    size_t n = (size_t)(tick - wave_start) < wave_len ? (size_t)(tick - wave_start) : wave_len;
    size_t gated = 0, pulses = 0, high[3] = {0, 0, 0};
    for (size_t i = 0; i < n && i < trig_cap; i++)
        for (int k = 0; k < 3; k++)
            high[k] += (trig[i] >> k) & 1;
    gated = high[0];
    for (size_t k = 0;; k++) {
        double t = k / 16000.0 - 5e-6;
        if (t * RATE >= (double)n)
            break;
        long i = (long)floor(t * RATE);
        pulses += i >= 0 && (size_t)i < trig_cap && (trig[i] & 1);
    }
    fprintf(logf_, "wave samples=%zu of=%zu gated=%zu pulses=%zu stopped=%d out2=%zu out3=%zu\n", n,
            wave_len, gated, pulses, stopped_wave, high[1], high[2]);
    fflush(logf_);
}

/* What the sensor reports: the true position plus its noise. */
static double sensed(int k)
{
    double p[3];
    sim_phys_position(&phys, p);
    if (noise_um <= 0)
        return p[k];
    uint64_t z = (rng += 0x9e3779b97f4a7c15ull), z2 = (rng += 0x9e3779b97f4a7c15ull);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull, z2 = (z2 ^ (z2 >> 30)) * 0xbf58476d1ce4e5b9ull;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebull, z2 = (z2 ^ (z2 >> 27)) * 0x94d049bb133111ebull;
    double u1 = (((z ^ (z >> 31)) >> 11) + 0.5) / 9007199254740992.0;
    double u2 = ((z2 ^ (z2 >> 31)) >> 11) / 9007199254740992.0;
    return p[k] + noise_um * sqrt(-2 * log(u1)) * cos(2 * M_PI * u2);
}

/* Advance the physics to now: one servo cycle at a time. */
static void advance(void)
{
    int64_t want = (now_ns() - t0_ns) * (int64_t)RATE / 1000000000;
    for (; tick < want; tick++) {
        if (running) {
            size_t i = (size_t)(tick - wave_start);
            if (i >= wave_len) {
                running = 0;
                stopped_wave = 0;
                log_wave();
                for (int k = 0; k < 3; k++)
                    target[k] = table[gen_table[k + 1]][wave_len - 1];
                sim_phys_gain(&phys, target, 0);
            } else {
                for (int k = 0; k < 3; k++)
                    target[k] = table[gen_table[k + 1]][i];
                if (i % (size_t)rtr == 0 && nrec < REC_MAX) {
                    for (int k = 0; k < 3; k++)
                        rec[nrec][k] = sensed(k); /* at the start of the cycle */
                    nrec++;
                }
            }
        }
        sim_phys_input(&phys, target); /* the truth's own delay: 50 us is one cycle */
        sim_phys_step(&phys);
    }
}

static int axis_of(const char *s)
{
    return s[0] >= '1' && s[0] <= '3' && !s[1] ? s[0] - '1' : -1;
}

static char out[1 << 21];
static size_t outn;

static void emit(const char *fmt, ...) __attribute__((format(printf, 1, 2)));
static void emit(const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    int k = vsnprintf(out + outn, sizeof out - outn, fmt, ap);
    va_end(ap);
    if (k > 0)
        outn += (size_t)k < sizeof out - outn ? (size_t)k : sizeof out - outn - 1;
}

/* A multi-line reply: every line but the last ends in space+LF. */
static void end_lines(void)
{
    if (outn >= 2 && out[outn - 1] == '\n' && out[outn - 2] == ' ') {
        out[outn - 2] = '\n';
        outn--;
    }
}

static void per_axis(char **tok, int n, double (*value)(int k))
{
    for (int i = 1; i < n; i++) {
        int k = axis_of(tok[i]);
        if (k < 0) {
            error_code = 15;
            outn = 0;
            return;
        }
        emit("%s=%.9f \n", tok[i], value(k));
    }
    end_lines();
}

static double true_pos(int k)
{
    double p[3];
    sim_phys_position(&phys, p);
    return p[k];
}
static double true_vel(int k)
{
    double v[3];
    sim_phys_velocity(&phys, v);
    return v[k];
}
static double v_pos(int k) { return sensed(k); }
static double v_target(int k) { return target[k]; }
static double v_ont(int k) { return fabs(target[k] - true_pos(k)) < 0.02; }
static double v_one(int k) { (void)k; return 1; }
static double v_min(int k) { (void)k; return 0; }
static double v_max(int k) { (void)k; return 200; }
static double v_svo(int k) { return servo[k]; }

static const char HELP[] =
    "The following commands are valid: \n*IDN? \nERR? \nHLP? \nSAI? \nSVO \nSVO? \nMOV \nMOV? \n"
    "POS? \nONT? \nFRF? \nTMN? \nTMX? \nWMS? \nWAV \nWCL \nWSL \nWTR \nWGC \nWGO \nWGO? \nTWC \n"
    "TWS \nDIO \nRTR \nDRC \nDRT \nDRL? \nDRR? \n#5 \n#7 \n#9 \n#24\n";

static void stop_all(void)
{
    if (running) {
        running = 0;
        stopped_wave = 1;
        log_wave();
    }
    for (int k = 0; k < 3; k++)
        target[k] = true_pos(k);
    sim_phys_gain(&phys, target, 0);
    error_code = 10;
}

/* One command line (without its LF): a reply, if it has one, goes to out. */
static void command(char *line)
{
    char *tok[4096];
    int n = 0;
    for (char *p = strtok(line, " "); p && n < 4096; p = strtok(NULL, " "))
        tok[n++] = p;
    if (!n)
        return;
    const char *c = tok[0];
    if (error_cmd[0] && !strcmp(c, error_cmd)) {
        error_code = error_value;
        return;
    }
    if (!strcmp(c, "*IDN?"))
        emit("(c)2026 fesla, E-727 emulator, 0000000000, 1.0.0\n");
    else if (!strcmp(c, "ERR?")) {
        emit("%d\n", error_code);
        error_code = 0;
    } else if (!strcmp(c, "HLP?")) {
        emit("%s", HELP);
    } else if (!strcmp(c, "SAI?"))
        emit("1 \n2 \n3\n");
    else if (!strcmp(c, "POS?"))
        per_axis(tok, n, v_pos);
    else if (!strcmp(c, "MOV?"))
        per_axis(tok, n, v_target);
    else if (!strcmp(c, "ONT?"))
        per_axis(tok, n, v_ont);
    else if (!strcmp(c, "FRF?"))
        per_axis(tok, n, v_one);
    else if (!strcmp(c, "TMN?"))
        per_axis(tok, n, v_min);
    else if (!strcmp(c, "TMX?"))
        per_axis(tok, n, v_max);
    else if (!strcmp(c, "SVO?"))
        per_axis(tok, n, v_svo);
    else if (!strcmp(c, "WMS?"))
        emit("1=%d\n", TABLE_MAX);
    else if (!strcmp(c, "DRL?"))
        emit("1=%zu\n", nrec);
    else if (!strcmp(c, "WGO?"))
        emit("1=%d \n2=%d \n3=%d\n", running, running, running);
    else if (!strcmp(c, "DRR?")) {
        size_t off = n > 1 ? strtoul(tok[1], NULL, 10) : 1, cnt = n > 2 ? strtoul(tok[2], NULL, 10) : 0;
        if (off < 1 || off - 1 + cnt > nrec) {
            error_code = 17;
            emit("\n");
            return;
        }
        emit("# REC_RATE = %d \n# NDATA = %zu \n# DIM = 3 \n# END_HEADER \n", rtr, cnt);
        for (size_t i = off - 1; i < off - 1 + cnt; i++)
            emit("%.9f %.9f %.9f \n", rec[i][0], rec[i][1], rec[i][2]);
        end_lines();
    } else if (!strcmp(c, "SVO")) {
        for (int i = 1; i + 1 < n; i += 2) {
            int k = axis_of(tok[i]);
            if (k < 0) {
                error_code = 15;
                return;
            }
            servo[k] = atoi(tok[i + 1]);
        }
    } else if (!strcmp(c, "MOV")) {
        if (running) {
            error_code = 73;
            return;
        }
        for (int i = 1; i + 1 < n; i += 2) {
            int k = axis_of(tok[i]);
            double v = strtod(tok[i + 1], NULL);
            if (k < 0) {
                error_code = 15;
                return;
            }
            if (!servo[k]) {
                error_code = 5;
                return;
            }
            if (!(v >= 0 && v <= 200)) {
                error_code = 7;
                return;
            }
            target[k] = v;
        }
    } else if (!strcmp(c, "WCL")) {
        for (int i = 1; i < n; i++) {
            int t = atoi(tok[i]);
            if (t >= 1 && t <= 3)
                tlen[t] = 0;
        }
    } else if (!strcmp(c, "WAV")) {
        /* WAV <table> <X|&> PNT <start> <n> <values...> */
        if (n < 6 || strcmp(tok[3], "PNT")) {
            error_code = 1;
            return;
        }
        int t = atoi(tok[1]);
        size_t start = strtoul(tok[4], NULL, 10), m = strtoul(tok[5], NULL, 10);
        if (t < 1 || t > 3 || (int)m != n - 6 || start < 1) {
            error_code = t < 1 || t > 3 ? 403 : 1;
            return;
        }
        if (start - 1 + m > TABLE_MAX) {
            error_code = 67;
            return;
        }
        if (tok[2][0] == 'X')
            tlen[t] = 0;
        if (start - 1 != tlen[t]) {
            error_code = 402;
            return;
        }
        for (size_t j = 0; j < m; j++)
            table[t][start - 1 + j] = strtod(tok[6 + j], NULL);
        tlen[t] = start - 1 + m;
    } else if (!strcmp(c, "WSL")) {
        for (int i = 1; i + 1 < n; i += 2)
            gen_table[atoi(tok[i]) & 3] = atoi(tok[i + 1]) & 3;
    } else if (!strcmp(c, "WTR") || !strcmp(c, "WGC") || !strcmp(c, "DRC") || !strcmp(c, "DRT")) {
        /* accepted as the driver uses them: rate 1, one cycle, actual positions, wave start */
    } else if (!strcmp(c, "RTR")) {
        rtr = n > 1 && atoi(tok[1]) > 0 ? atoi(tok[1]) : 1;
    } else if (!strcmp(c, "TWC")) {
        memset(trig, 0, trig_cap);
    } else if (!strcmp(c, "TWS")) {
        for (int i = 1; i + 2 < n; i += 3) {
            size_t point = strtoul(tok[i + 1], NULL, 10);
            int line = atoi(tok[i]);
            if (line >= 1 && line <= 3 && point >= 1 && point <= trig_cap) {
                uint8_t bit = (uint8_t)(1u << (line - 1));
                trig[point - 1] = (uint8_t)(atoi(tok[i + 2]) ? trig[point - 1] | bit : trig[point - 1] & ~bit);
            }
        }
    } else if (!strcmp(c, "DIO")) {
        if (n > 2 && atoi(tok[1]) == 1)
            dio_level = atoi(tok[2]);
    } else if (!strcmp(c, "WGO")) {
        int start = 0;
        for (int i = 1; i + 1 < n; i += 2)
            start |= atoi(tok[i + 1]) != 0;
        if (!start) {
            if (running)
                stop_all(), error_code = 0;
            return;
        }
        if (running) {
            error_code = 73;
            return;
        }
        size_t len = tlen[gen_table[1]];
        if (!len || tlen[gen_table[2]] != len || tlen[gen_table[3]] != len) {
            error_code = 400;
            return;
        }
        running = 1;
        sim_phys_gain(&phys, target, 1); /* the stage's gain acts about where the wave starts */
        wave_start = tick;
        wave_len = len;
        nrec = 0;
    } else if (c[strlen(c) - 1] == '?') {
        error_code = 2; /* an unknown query: no answer at all */
    } else {
        error_code = 2;
    }
}

static struct emu_noise noise; /* --noise SEED P */

static void reply(int fd)
{
    if (armed)
        emu_noise_apply(&noise, out, &outn, sizeof out);
    if (!outn)
        return;
    replies += armed;
    if (garble_after >= 0 && replies > garble_after) {
        for (size_t i = 0; i + 1 < outn; i++)
            out[i] = "x#@!~"[i % 5];
    }
    emu_write_all(fd, out, outn);
    outn = 0;
}

static void serve(int fd)
{
    char buf[1 << 16];
    size_t n = 0;
    armed = !after_cmd[0];
    armed_ns = now_ns();
    for (;;) {
        if (emu_hang_up) { /* once: the next connection is served again */
            emu_hang_up = 0;
            return;
        }
        if (armed && close_after > 0 && (now_ns() - armed_ns) * 1e-9 >= close_after)
            return;
        ssize_t got = emu_read(fd, buf + n, sizeof buf - n, 10);
        if (got == 0)
            continue;
        if (got < 0)
            return;
        n += (size_t)got;
        advance();
        size_t start = 0;
        for (size_t i = 0; i < n; i++) {
            unsigned char ch = (unsigned char)buf[i];
            if (i == start && (ch == 5 || ch == 7 || ch == 9 || ch == 24 || ch == 27)) {
                commands += armed;
                if (hanging()) {
                    start = i + 1;
                    continue;
                }
                if (ch == 5) {
                    unsigned m = 0;
                    for (int k = 0; k < 3; k++)
                        m |= (fabs(target[k] - true_pos(k)) > 0.02 || fabs(true_vel(k)) > 10) << k;
                    emit("%x\n", m);
                } else if (ch == 7)
                    emit("%c\n", 0xB1);
                else if (ch == 9)
                    emit("%x\n", running ? 7 : 0);
                else
                    stop_all();
                reply(fd);
                start = i + 1;
            } else if (ch == '\n') {
                buf[i] = 0;
                size_t al = strlen(after_cmd);
                if (!armed && !strncmp(buf + start, after_cmd, al) &&
                    (buf[start + al] == ' ' || buf[start + al] == 0))
                    armed = 1, armed_ns = now_ns();
                commands += armed;
                if (!hanging()) {
                    command(buf + start);
                    reply(fd);
                }
                start = i + 1;
            }
        }
        memmove(buf, buf + start, n - start);
        n -= start;
        if (n == sizeof buf)
            n = 0; /* a line without end: dropped */
    }
}

/* The true stage from "key=value,key=value" with the sim stage's keys (truth.h), plus noise_um. */
struct stage_opts {
    struct sim_truth_opts t;
    double noise_um;
};
static const struct fesla_option_spec stage_spec[] = {
    SIM_TRUTH_OPTIONS(struct stage_opts, t),
    {"noise_um", FESLA_OPT_DOUBLE, offsetof(struct stage_opts, noise_um), "0.001", 0, 1, NULL,
     "sensor noise (rms) on reported positions"},
    {NULL, 0, 0, NULL, 0, 0, NULL, NULL},
};

static int stage_setup(char *spec)
{
    struct fesla_option items[48];
    size_t n = 0;
    for (char *kv = strtok(spec, ","); kv && n < 48; kv = strtok(NULL, ",")) {
        char *eq = strchr(kv, '=');
        items[n].key = kv;
        items[n].value = eq ? eq + 1 : NULL;
        if (eq)
            *eq = 0;
        n++;
    }
    struct fesla_options opts = {n, items};
    struct stage_opts o;
    struct sim_truth t;
    struct fesla_derr e = {0, ""};
    double x0[3] = {100, 100, 100};
    if (fesla_options_parse(stage_spec, &opts, &o, "gcs-emu --stage", &e) ||
        sim_truth_resolve(&o.t, &t, &e, "gcs-emu --stage")) {
        fprintf(stderr, "%s\n", e.message);
        return -1;
    }
    noise_um = o.noise_um;
    if (sim_phys_init(&phys, &t, 1 / RATE, x0)) {
        fprintf(stderr, "gcs-emu --stage: delay: too long\n");
        return -1;
    }
    return 0;
}

int main(int argc, char **argv)
{
    int pty = 0, port = -1;
    char stage[1024] = "";
    emu_hang_up_on_signal(); /* SIGUSR1: the connection drops now */
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--pty"))
            pty = 1;
        else if (!strcmp(argv[i], "--tcp") && i + 1 < argc)
            port = atoi(argv[++i]);
        else if (!strcmp(argv[i], "--log") && i + 1 < argc)
            logf_ = fopen(argv[++i], "w");
        else if (!strcmp(argv[i], "--garble-after") && i + 1 < argc)
            garble_after = atol(argv[++i]);
        else if (!strcmp(argv[i], "--hang-after") && i + 1 < argc)
            hang_after = atol(argv[++i]);
        else if (!strcmp(argv[i], "--hang-count") && i + 1 < argc)
            hang_count = atol(argv[++i]);
        else if (!strcmp(argv[i], "--close-after") && i + 1 < argc)
            close_after = atof(argv[++i]);
        else if (!strcmp(argv[i], "--noise") && i + 2 < argc) {
            emu_noise_init(&noise, argv[i + 1], argv[i + 2]);
            i += 2;
        } else if (!strcmp(argv[i], "--stage") && i + 1 < argc)
            snprintf(stage, sizeof stage, "%s", argv[++i]);
        else if (!strcmp(argv[i], "--after") && i + 1 < argc)
            snprintf(after_cmd, sizeof after_cmd, "%s", argv[++i]);
        else if (!strcmp(argv[i], "--error-on") && i + 1 < argc) {
            char *eq = strchr(argv[++i], '=');
            if (eq) {
                snprintf(error_cmd, sizeof error_cmd, "%.*s", (int)(eq - argv[i]), argv[i]);
                error_value = atoi(eq + 1);
            }
        } else {
            fprintf(stderr, "usage: gcs-emu --pty | --tcp PORT [--log FILE] [--garble-after N] "
                            "[--hang-after N [--hang-count M]] [--error-on CMD=CODE] [--close-after S] [--after CMD] "
                            "[--noise SEED P] [--stage KEY=VALUE,...]\n");
            return 2;
        }
    }
    if (stage_setup(stage))
        return 2;
    for (int k = 0; k < 3; k++)
        target[k] = 100;
    for (int t = 1; t <= 3; t++)
        table[t] = calloc(TABLE_MAX, sizeof(double));
    trig_cap = TABLE_MAX;
    trig = calloc(trig_cap, 1);
    rec = calloc(REC_MAX, sizeof *rec);
    t0_ns = now_ns();
    setvbuf(stdout, NULL, _IOLBF, 0);
    if (pty) {
        int fd = emu_open_pty();
        if (fd < 0)
            return 1;
        serve(fd);
        return 0;
    }
    int s = socket(AF_INET, SOCK_STREAM, 0), one = 1;
    setsockopt(s, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
    struct sockaddr_in a = {.sin_family = AF_INET, .sin_port = htons(port < 0 ? 0 : port),
                            .sin_addr.s_addr = htonl(INADDR_LOOPBACK)};
    socklen_t al = sizeof a;
    if (bind(s, (struct sockaddr *)&a, sizeof a) || listen(s, 1) || getsockname(s, (struct sockaddr *)&a, &al))
        return 1;
    printf("TCP %d\n", ntohs(a.sin_port));
    for (;;) {
        int c = accept(s, NULL, NULL);
        if (c < 0)
            continue;
        serve(c); /* one connection at a time, as the E-727 */
        close(c);
    }
}
