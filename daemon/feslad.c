/* feslad — the fesla daemon: owns the instrument, executes cuts, answers every client.
 *
 *   feslad [--config FILE | --sim] [--command EP] [--events EP] [--data-dir DIR]
 *          [--plugin-dir DIR] [--verbose]
 *   feslad --check-config FILE      validate (exit 0, or 2 naming the offending key)
 *   feslad --make-safe [--config F] open the beam devices, make them safe, exit (ExecStopPost)
 *   feslad --list-drivers           one line per driver module
 *   feslad --describe NAME          a module's devices and their options
 *   feslad --list-ports             serial ports, with their USB identities
 *   feslad --version | --help
 *
 * This file reads the command line and the configuration, then opens the daemon (daemon.c;
 * feslad.h says which thread owns what), runs the control loop until SIGTERM or SIGINT and
 * closes it with the beam made safe first (exit 0).
 */
#include "feslad.h"

#include "fesla-driver-util.h"
#include "log.h"
#include "serial.h"

#include <errno.h>
#include <getopt.h>
#include <hdf5.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/resource.h>
#include <sys/signalfd.h>
#include <systemd/sd-daemon.h>
#include <unistd.h>
#include <zmq.h>

#ifndef FESLA_VERSION
#define FESLA_VERSION "0"
#endif


static int usage(FILE *f, int rc)
{
    fprintf(f,
            "usage: feslad [--config FILE | --sim] [--command EP] [--events EP] [--data-dir DIR]\n"
            "              [--plugin-dir DIR] [--verbose]\n"
            "       feslad --check-config FILE [--plugin-dir DIR]\n"
            "       feslad --make-safe [--config FILE] [--plugin-dir DIR]\n"
            "       feslad --list-drivers [--plugin-dir DIR]\n"
            "       feslad --describe NAME [--plugin-dir DIR]\n"
            "       feslad --list-ports\n"
            "       feslad --version | --help\n"
            "\n"
            "  --config FILE     configuration (default /etc/fesla/feslad.conf)\n"
            "  --sim             run on the built-in, all-simulated instrument\n"
            "  --command EP      command endpoint (default %s)\n"
            "  --events EP       event endpoint (default %s)\n"
            "  --data-dir DIR    where run files go\n"
            "  --plugin-dir DIR  driver modules\n",
            DEFAULT_COMMAND_EP, DEFAULT_EVENTS_EP);
    return rc;
}

static void describe(const struct fesla_module *m)
{
    static const char *types[] = {"", "number", "integer", "true/false", "text", "choice"};
    printf("%s: %s\n", m->name, m->description);
    for (size_t i = 0; i < m->nfactories; i++) {
        const struct fesla_factory *f = m->factories[i];
        printf("\n[%s] driver = %s: %s\n", fesla_kind_name(f->kind), m->name, f->description);
        for (const struct fesla_option_spec *o = f->options; o && o->key; o++) {
            printf("  %-24s %-10s default %-10s %s", o->key, types[o->type], o->def ? o->def : "-",
                   o->help ? o->help : "");
            if (o->type == FESLA_OPT_ENUM && o->choices) {
                printf(" (");
                for (int k = 0; o->choices[k]; k++)
                    printf("%s%s", k ? ", " : "", o->choices[k]);
                printf(")");
            } else if (o->type == FESLA_OPT_DOUBLE || o->type == FESLA_OPT_INT) {
                printf(" [%g, %g]", o->min, o->max);
            }
            printf("\n");
        }
    }
}

static int drivers_command(const char *dir, const char *show)
{
    struct fesla_loader *l = fesla_loader_new();
    struct fesla_derr err = {0, ""};
    if (fesla_loader_scan(l, dir, &err) < 0) {
        fprintf(stderr, "feslad: %s\n", err.message);
        fesla_loader_free(l);
        return 1;
    }
    for (size_t i = 0; i < fesla_loader_failures(l); i++) /* modules that did not load */
        fprintf(stderr, "feslad: %s\n", fesla_loader_failure(l, i));
    int rc = 0;
    if (show) {
        const struct fesla_module *m = fesla_loader_find(l, show);
        if (m)
            describe(m);
        else {
            fprintf(stderr, "feslad: --describe: no driver module named %s in %s\n", show, dir);
            rc = 2;
        }
    } else {
        for (size_t i = 0; i < fesla_loader_count(l); i++) {
            char line[512];
            fesla_loader_describe(fesla_loader_module(l, i), line, sizeof line);
            printf("%s\n", line);
        }
    }
    fesla_loader_free(l);
    return rc;
}

/* ---- the control thread --------------------------------------------------------------------- */

static void on_signal(struct daemon *d, void *ctx)
{
    int fd = *(int *)ctx;
    struct signalfd_siginfo si;
    if (read(fd, &si, sizeof si) == sizeof si) {
        log_info("signal %d: stopping", (int)si.ssi_signo);
        d->stopping = 1;
    }
}

/* The loop, and what systemd hears: the watchdog is petted only by a loop whose motion thread
 * is alive, and STATUS follows the state. */
static void loop(struct daemon *d)
{
    uint64_t wd_usec = 0;
    int wd = sd_watchdog_enabled(0, &wd_usec) > 0;
    int64_t next_wd = 0, next_status = 0;
    char last_status[64] = "";
    while (!d->stopping) {
        daemon_turn(d, 10);
        int64_t now = fesla_now_ns();
        if (wd && now >= next_wd) {
            if (now - atomic_load(&d->motion.heartbeat_ns) < 5000000000LL)
                sd_notify(0, "WATCHDOG=1");
            next_wd = now + (int64_t)wd_usec * 1000 / 2;
        }
        if (now >= next_status) {
            char st[64];
            snprintf(st, sizeof st, "%s%s", supervisor_state(d), d->sup.armed_until_ns ? ", armed" : "");
            if (strcmp(st, last_status)) {
                sd_notifyf(0, "STATUS=%s", st);
                snprintf(last_status, sizeof last_status, "%s", st);
            }
            next_status = now + 100000000;
        }
    }
}

/* The control thread answers clients and stops the beam on abort: on a busy machine it should
 * not wait behind the camera and the writer for a CPU. A higher weight (nice -10), not real
 * time: it parses whatever clients send, and a real-time thread that spins stops the box. */
static void raise_control_priority(void)
{
    if (setpriority(PRIO_PROCESS, (id_t)gettid(), -10))
        log_info("control thread: normal priority (%s)", strerror(errno));
    else
        log_info("control thread: nice -10");
}

static void lock_memory(const struct daemon *d)
{
    if (!d->cfg.daemon.lock_memory)
        return;
#if defined(__SANITIZE_ADDRESS__)
    log_info("memory not locked: AddressSanitizer maps terabytes of shadow memory");
#else
    if (mlockall(MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT))
        log_warn("memory not locked (mlockall: %s); page faults may delay the motion thread",
                 strerror(errno));
    else
        log_info("memory locked");
#endif
}

struct options {
    const char *config, *command, *events, *data, *plugins, *check, *show;
    int sim, list, verbose, make_safe;
};

/* The command line; -1 to exit with *rc. */
static int parse_options(int argc, char **argv, struct options *o, int *rc)
{
    enum { O_CONFIG = 1, O_SIM, O_COMMAND, O_EVENTS, O_DATA, O_PLUGINS, O_CHECK, O_LIST,
           O_DESCRIBE, O_VERSION, O_HELP, O_VERBOSE, O_SAFE, O_PORTS };
    static const struct option longopts[] = {
        {"config", required_argument, 0, O_CONFIG},     {"sim", no_argument, 0, O_SIM},
        {"command", required_argument, 0, O_COMMAND},   {"events", required_argument, 0, O_EVENTS},
        {"data-dir", required_argument, 0, O_DATA},     {"plugin-dir", required_argument, 0, O_PLUGINS},
        {"check-config", required_argument, 0, O_CHECK}, {"list-drivers", no_argument, 0, O_LIST},
        {"describe", required_argument, 0, O_DESCRIBE}, {"version", no_argument, 0, O_VERSION},
        {"help", no_argument, 0, O_HELP},                {"verbose", no_argument, 0, O_VERBOSE},
        {"make-safe", no_argument, 0, O_SAFE},           {"list-ports", no_argument, 0, O_PORTS},
        {0, 0, 0, 0}};
    int c;
    while ((c = getopt_long(argc, argv, "hv", longopts, NULL)) != -1) {
        switch (c) {
        case O_CONFIG: o->config = optarg; break;
        case O_SIM: o->sim = 1; break;
        case O_COMMAND: o->command = optarg; break;
        case O_EVENTS: o->events = optarg; break;
        case O_DATA: o->data = optarg; break;
        case O_PLUGINS: o->plugins = optarg; break;
        case O_CHECK: o->check = optarg; break;
        case O_LIST: o->list = 1; break;
        case O_DESCRIBE: o->show = optarg; break;
        case O_VERSION:
            printf("feslad %s (API %d)\n", FESLA_VERSION, FESLA_API_VERSION);
            *rc = 0;
            return -1;
        case 'h':
        case O_HELP: *rc = usage(stdout, 0); return -1;
        case 'v':
        case O_VERBOSE: o->verbose = 1; break;
        case O_SAFE: o->make_safe = 1; break;
        case O_PORTS:
            *rc = fesla_serial_list(stdout) < 0 ? 1 : 0;
            return -1;
        default: *rc = usage(stderr, 2); return -1;
        }
    }
    if (optind != argc || (o->config && o->sim)) {
        *rc = usage(stderr, 2);
        return -1;
    }
    return 0;
}

/* The configuration with the command line's overrides; 2 (after saying why) if it is bad. */
static int load_config(struct daemon *d, const struct options *o)
{
    char err[640];
    const char *path = o->check ? o->check : o->sim ? NULL : o->config ? o->config : "/etc/fesla/feslad.conf";
    if (config_load(&d->cfg, path, err, sizeof err)) {
        fprintf(stderr, "feslad: %s\n", err);
        return 2;
    }
    /* a directory named on the command line may be relative to where feslad was started */
    char dirs[2][4096], cwd[2048];
    const char *given[2] = {o->data, o->plugins};
    for (int i = 0; i < 2; i++)
        if (given[i] && given[i][0] && given[i][0] != '/' && getcwd(cwd, sizeof cwd)) {
            snprintf(dirs[i], sizeof dirs[i], "%s/%s", cwd, given[i]);
            given[i] = dirs[i];
        }
    const char *over[][2] = {{"command", o->command}, {"events", o->events}, {"data_dir", given[0]},
                             {"plugin_dir", given[1]}};
    for (int i = 0; i < 4; i++)
        if (over[i][1] && config_set(&d->cfg, "daemon", over[i][0], over[i][1], err, sizeof err)) {
            fprintf(stderr, "feslad: --%s: %s\n", over[i][0], err);
            return 2;
        }
    return 0;
}

/* --make-safe and --check-config: use the configuration, start nothing. */
static int one_shot(struct daemon *d, const struct options *o)
{
    char err[640];
    int rc = 0;
    if (o->make_safe) {
        int failed = instrument_make_safe(&d->cfg, d->plugin_dir, err, sizeof err);
        if (failed)
            fprintf(stderr, "feslad: --make-safe: %d device(s) not reached: %s\n", failed, err);
        rc = failed ? 1 : 0;
    } else if (instrument_check(&d->cfg, d->plugin_dir, err, sizeof err)) {
        fprintf(stderr, "feslad: %s\n", err);
        return 2;
    } else {
        printf("%s: ok\n", o->check);
    }
    config_free(&d->cfg);
    return rc;
}

/* Signals are read in the loop: every thread started after this inherits the block. */
static int block_signals(void)
{
    sigset_t mask;
    sigemptyset(&mask);
    sigaddset(&mask, SIGINT);
    sigaddset(&mask, SIGTERM);
    sigaddset(&mask, SIGHUP);
    pthread_sigmask(SIG_BLOCK, &mask, NULL);
    signal(SIGPIPE, SIG_IGN);
    signal(SIGXFSZ, SIG_IGN); /* a file-size limit is a write error to report, not a crash */
    return signalfd(-1, &mask, SFD_CLOEXEC | SFD_NONBLOCK);
}

int main(int argc, char **argv)
{
    struct options o = {0};
    int rc;
    if (parse_options(argc, argv, &o, &rc))
        return rc;
    log_init(o.verbose);
    /* HDF5 is told before anything else not to close files itself at exit: after a write
     * error its own cleanup crashes on the file it failed to close, and a file left open is
     * readable after `h5clear -s` anyway */
    H5dont_atexit();
    static struct daemon D;
    struct daemon *d = &D;
    const char *dir = o.plugins ? o.plugins : fesla_default_plugin_dir();
    if (o.list || o.show)
        return drivers_command(dir, o.show);
    if ((rc = load_config(d, &o)))
        return rc;
    d->plugin_dir = !o.plugins && d->cfg.daemon.plugin_dir[0] ? d->cfg.daemon.plugin_dir : dir;
    if (o.make_safe || o.check)
        return one_shot(d, &o);
    int sigfd = block_signals();
    log_info("feslad %s starting (%s)", FESLA_VERSION, d->cfg.source);
    lock_memory(d);
    char err[640];
    if (daemon_open(d, err, sizeof err)) {
        log_error("%s", err);
        config_free(&d->cfg);
        return 1;
    }
    daemon_watch(d, NULL, sigfd, on_signal, &sigfd);
    raise_control_priority(); /* after the threads started: they keep the default weight */
    sd_notify(0, "READY=1\nSTATUS=idle");
    log_info("ready");
    loop(d);
    sd_notify(0, "STOPPING=1");
    daemon_close(d);
    return 0;
}
