/* shutter-emu — a shutter controller on a pseudo-terminal: a Uniblitz VMM-D3/D1 or a Thorlabs
 * SC10, speaking its own protocol, so the uniblitz and sc10 drivers are tested through their
 * real code path.
 *
 *   shutter-emu --uniblitz [--model d1|d3] [--address N] | --sc10
 *               [--log FILE] [--blade-ms MS] [--interlock] [--stuck]
 *               [--hang-after N] [--garble-after N] [--close-after S] [--noise SEED P]
 *
 * Prints "PTY /dev/pts/N" and serves until killed. Uniblitz: one byte per command, no reply;
 * the emulated unit has --address (default 0) and answers bytes for it and for all units
 * (base 64); other bytes are logged as ignored. SC10: CR-terminated commands, echo, reply,
 * "> " prompt; ens toggles, CMD_NOT_DEFINED for what it does not know. The blade follows the
 * enable after --blade-ms (default 2). Faults: an open interlock (the blade stays shut,
 * interlock? = 1), a stuck blade (never opens), no reply after the N-th command, garbage
 * after the N-th reply, hang-up S seconds after start or on SIGUSR1 (an unplugged adapter), SC10 replies
 * corrupted with probability P (emu.h).
 *
 * --log writes one line per change, "T_MONO_S EVENT", EVENT one of "open CH", "close CH" (the
 * blade of channel CH, 1-based, after the blade time), "ignored 0xNN", "enable 0|1",
 * "mode N", "command TEXT". T is CLOCK_MONOTONIC, comparable with the daemon's clock.
 */
#include "emu.h"

#include <stdarg.h>
#include <string.h>

static FILE *logf_;
static int sc10, model_d3 = 1, address, interlock, stuck;
static double blade_s = 0.002, close_after;
static long hang_after = -1, garble_after = -1, commands, replies;

/* channels 1..3; a change is commanded at `at` and the blade follows blade_s later */
static struct {
    int cmd, blade;
    int64_t at;
} ch[4];

static void note(const char *fmt, ...)
{
    if (!logf_)
        return;
    va_list ap;
    va_start(ap, fmt);
    fprintf(logf_, "%.6f ", emu_now_ns() * 1e-9);
    vfprintf(logf_, fmt, ap);
    fputc('\n', logf_);
    fflush(logf_);
    va_end(ap);
}

static void command_channel(int c, int open)
{
    if (ch[c].cmd != open)
        ch[c].at = emu_now_ns();
    ch[c].cmd = open;
}

/* The blades move on their own time: log each one when it gets there. */
static void advance(void)
{
    int64_t now = emu_now_ns();
    for (int c = 1; c <= 3; c++) {
        int target = ch[c].cmd && !interlock && !stuck;
        if (ch[c].blade != target && now - ch[c].at >= (int64_t)(blade_s * 1e9)) {
            ch[c].blade = target;
            note("%s %d", target ? "open" : "close", c);
        }
    }
}

/* ---- Uniblitz ------------------------------------------------------------------------------ */

static void uniblitz_byte(unsigned char b)
{
    int off;
    if (b >= 64 && b < 72)
        off = b - 64;
    else if (b >= 128 && (b - 128) / 16 == address && (b - 128) % 16 < 8)
        off = (b - 128) % 16;
    else {
        note("ignored 0x%02x", b);
        return;
    }
    if (model_d3) {
        if (off >= 6)
            for (int c = 1; c <= 3; c++)
                command_channel(c, off == 6);
        else
            command_channel(off / 2 + 1, off % 2 == 0);
    } else if (off == 0 || off == 1 || off == 4 || off == 5) {
        command_channel(off / 4 + 1, off % 2 == 0); /* A +0/+1, B +4/+5 */
    } else {
        note("ignored 0x%02x", b); /* trigger and reset: not emulated */
    }
}

/* ---- SC10 ---------------------------------------------------------------------------------- */

static int enabled, mode = 1, open_ms = 10, shut_ms = 10;
static char out[512];
static size_t outn;

static void emit(const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    int k = vsnprintf(out + outn, sizeof out - outn, fmt, ap);
    va_end(ap);
    if (k > 0)
        outn += (size_t)k < sizeof out - outn ? (size_t)k : sizeof out - outn - 1;
}

static void sc10_command(const char *c)
{
    note("command %s", c);
    emit("%s\r", c);
    if (!strcmp(c, "id?") || !strcmp(c, "*idn?"))
        emit("THORLABS SC10 VERSION 1.07\r");
    else if (!strcmp(c, "ens")) {
        enabled = !enabled;
        note("enable %d", enabled);
        command_channel(1, enabled && mode == 1);
    } else if (!strcmp(c, "ens?"))
        emit("%d\r", enabled);
    else if (!strcmp(c, "closed?"))
        emit("%d\r", !ch[1].blade);
    else if (!strcmp(c, "interlock?"))
        emit("%d\r", interlock);
    else if (!strcmp(c, "mode?"))
        emit("%d\r", mode);
    else if (!strncmp(c, "mode=", 5) && atoi(c + 5) >= 1 && atoi(c + 5) <= 5) {
        mode = atoi(c + 5);
        note("mode %d", mode);
        command_channel(1, enabled && mode == 1);
    } else if (!strcmp(c, "open?"))
        emit("%d\r", open_ms);
    else if (!strncmp(c, "open=", 5))
        open_ms = atoi(c + 5);
    else if (!strcmp(c, "shut?"))
        emit("%d\r", shut_ms);
    else if (!strncmp(c, "shut=", 5))
        shut_ms = atoi(c + 5);
    else
        emit("CMD_NOT_DEFINED\r");
    emit("> ");
}

static struct emu_noise noise; /* --noise SEED P */

static void sc10_reply(int fd)
{
    replies++;
    emu_noise_apply(&noise, out, &outn, sizeof out);
    if (garble_after >= 0 && replies > garble_after)
        for (size_t i = 0; i < outn; i++)
            out[i] = (char)(out[i] ^ 0x5a);
    emu_write_all(fd, out, outn);
    outn = 0;
}

/* -------------------------------------------------------------------------------------------- */

static void serve(int fd)
{
    char buf[256];
    size_t n = 0;
    int64_t opened = emu_now_ns();
    for (;;) {
        advance();
        if (emu_hang_up || (close_after > 0 && (emu_now_ns() - opened) * 1e-9 >= close_after))
            return;
        ssize_t got = emu_read(fd, buf + n, sizeof buf - n, 1);
        if (got == 0)
            continue;
        if (got < 0)
            return;
        advance(); /* the state before this command */
        if (!sc10) {
            for (ssize_t i = 0; i < got; i++)
                if (!(hang_after >= 0 && ++commands > hang_after))
                    uniblitz_byte((unsigned char)buf[i]);
            continue;
        }
        n += (size_t)got;
        size_t start = 0;
        for (size_t i = 0; i < n; i++)
            if (buf[i] == '\r') {
                buf[i] = 0;
                if (!(hang_after >= 0 && ++commands > hang_after)) {
                    sc10_command(buf + start);
                    sc10_reply(fd);
                }
                start = i + 1;
            }
        memmove(buf, buf + start, n - start);
        n -= start;
        if (n == sizeof buf)
            n = 0; /* a line without end: dropped */
    }
}

int main(int argc, char **argv)
{
    int kind = -1;
    emu_hang_up_on_signal();
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--uniblitz"))
            kind = 0;
        else if (!strcmp(a, "--sc10"))
            kind = 1;
        else if (!strcmp(a, "--model") && v && (!strcmp(v, "d1") || !strcmp(v, "d3")))
            model_d3 = !strcmp(argv[++i], "d3");
        else if (!strcmp(a, "--address") && v)
            address = atoi(argv[++i]);
        else if (!strcmp(a, "--log") && v)
            logf_ = fopen(argv[++i], "w");
        else if (!strcmp(a, "--blade-ms") && v)
            blade_s = atof(argv[++i]) * 1e-3;
        else if (!strcmp(a, "--interlock"))
            interlock = 1;
        else if (!strcmp(a, "--stuck"))
            stuck = 1;
        else if (!strcmp(a, "--hang-after") && v)
            hang_after = atol(argv[++i]);
        else if (!strcmp(a, "--garble-after") && v)
            garble_after = atol(argv[++i]);
        else if (!strcmp(a, "--close-after") && v)
            close_after = atof(argv[++i]);
        else if (!strcmp(a, "--noise") && v && i + 2 < argc) {
            emu_noise_init(&noise, argv[i + 1], argv[i + 2]);
            i += 2;
        } else
            kind = -2;
    }
    if (kind < 0) {
        fprintf(stderr, "usage: shutter-emu --uniblitz [--model d1|d3] [--address N] | --sc10 "
                        "[--log FILE] [--blade-ms MS] [--interlock] [--stuck] [--hang-after N] "
                        "[--garble-after N] [--close-after S] [--noise SEED P]\n");
        return 2;
    }
    sc10 = kind == 1;
    int fd = emu_open_pty();
    if (fd < 0)
        return 1;
    serve(fd);
    return 0;
}
