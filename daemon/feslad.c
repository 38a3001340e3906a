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
 * This file starts the threads (see feslad.h for who owns what), runs the control thread's
 * loop and shuts down with the beam made safe first. SIGTERM and SIGINT end it with exit 0.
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

#define MOTION_EP "inproc://fesla-motion"
#define PLANNER_EP "inproc://fesla-planner"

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

static void on_motion(struct daemon *d)
{
    struct motion_msg m;
    while (zmq_recv(d->motion_sock, &m, sizeof m, ZMQ_DONTWAIT) == (int)sizeof m) {
        switch (m.type) {
        case MSG_SNAPSHOT:
            d->snap = m.snap;
            d->have_snap = 1;
            break;
        case MSG_FAULT:
            supervisor_fault(d, m.code, m.message);
            break;
        case MSG_CUT_STARTED:
            api_cut_started(d, m.job);
            break;
        case MSG_JOB_DONE:
            api_job_done(d, m.job);
            break;
        }
    }
}

static void on_planner(struct daemon *d)
{
    struct plan_request *q;
    while (zmq_recv(d->planner_sock, &q, sizeof q, ZMQ_DONTWAIT) == (int)sizeof q)
        api_plan_done(d, q);
}

static void drain_log(struct daemon *d)
{
    int level;
    char line[400];
    unsigned dropped;
    for (int i = 0; i < 64 && log_next(&level, line, sizeof line, &dropped); i++) {
        json_t *ev = json_pack("{ssss}", "level", log_level_name(level), "message", line);
        if (dropped)
            json_object_set_new(ev, "dropped_before", json_integer(dropped));
        publish(d, "log", ev);
    }
}

static void loop(struct daemon *d)
{
    uint64_t wd_usec = 0;
    int wd = sd_watchdog_enabled(0, &wd_usec) > 0;
    int64_t next_wd = 0, next_status = 0;
    char last_status[64] = "";
    while (!d->stopping) {
        zmq_pollitem_t it[6] = {
            {d->cmd, 0, ZMQ_POLLIN, 0},          {d->motion_sock, 0, ZMQ_POLLIN, 0},
            {d->planner_sock, 0, ZMQ_POLLIN, 0}, {NULL, d->sigfd, ZMQ_POLLIN, 0},
        };
        int n = 4;
        if (d->zap)
            it[n++] = (zmq_pollitem_t){d->zap, 0, ZMQ_POLLIN, 0};
        if (d->acq_sock)
            it[n++] = (zmq_pollitem_t){d->acq_sock, 0, ZMQ_POLLIN, 0};
        if (zmq_poll(it, n, 10) < 0 && zmq_errno() != EINTR)
            break;
        if (it[3].revents & ZMQ_POLLIN) {
            struct signalfd_siginfo si;
            if (read(d->sigfd, &si, sizeof si) == sizeof si) {
                log_info("signal %d: stopping", (int)si.ssi_signo);
                d->stopping = 1;
            }
        }
        for (int i = 4; i < n; i++) {
            if (!(it[i].revents & ZMQ_POLLIN))
                continue;
            if (it[i].socket == d->zap)
                auth_handle(&d->auth, d->zap);
            else
                session_on_writer(d);
        }
        if (it[1].revents & ZMQ_POLLIN)
            on_motion(d);
        if (it[2].revents & ZMQ_POLLIN)
            on_planner(d);
        /* a burst of clients is served in turns with everything else */
        for (int i = 0; i < 64 && (it[0].revents & ZMQ_POLLIN); i++) {
            int ev = 0;
            size_t sz = sizeof ev;
            zmq_getsockopt(d->cmd, ZMQ_EVENTS, &ev, &sz);
            if (!(ev & ZMQ_POLLIN))
                break;
            server_handle_command(d);
        }
        supervisor_tick(d);
        session_tick(d);
        protocol_tick(d);
        drain_log(d);
        int64_t now = fesla_now_ns();
        /* the watchdog is petted only by a loop whose motion thread is alive */
        if (wd && now >= next_wd) {
            if (now - atomic_load(&d->motion.heartbeat_ns) < 5000000000LL)
                sd_notify(0, "WATCHDOG=1");
            next_wd = now + (int64_t)wd_usec * 1000 / 2;
        }
        if (now >= next_status) {
            char st[64];
            snprintf(st, sizeof st, "%s%s", supervisor_state(d), d->armed_until_ns ? ", armed" : "");
            if (strcmp(st, last_status)) {
                sd_notifyf(0, "STATUS=%s", st);
                snprintf(last_status, sizeof last_status, "%s", st);
            }
            next_status = now + 100000000;
        }
    }
}

/* Beam first, then finish the running job, then take everything down. */
static void shutdown_daemon(struct daemon *d)
{
    sd_notify(0, "STOPPING=1");
    supervisor_abort(d, ABORT_EXIT);
    instrument_beam_safe(&d->in);
    d->in.stage->ops->safe(d->in.stage);
    int64_t until = fesla_now_ns() + 3000000000LL;
    while (d->job && fesla_now_ns() < until) {
        zmq_pollitem_t it = {d->motion_sock, 0, ZMQ_POLLIN, 0};
        zmq_poll(&it, 1, 20);
        on_motion(d);
    }
    if (d->job)
        log_error("the motion thread did not finish its job in 3 s; leaving anyway (beam safe)");
    protocol_shutdown(d);
    session_shutdown(d); /* the run file is closed with everything up to now */
    motion_stop(&d->motion);
    on_motion(d);
    const void *stop = NULL;
    zmq_send(d->planner_sock, &stop, sizeof stop, 0);
    planner_stop(d->planner);
    on_planner(d);
    while (d->pending)
        pending_drop(d, d->pending);
    plan_cache_free(&d->plans);
    json_decref(d->last_cut);
    server_close(d);
    zmq_close(d->motion_sock);
    zmq_close(d->planner_sock);
    if (d->acq_sock)
        zmq_close(d->acq_sock);
    instrument_close(&d->in);
    zmq_ctx_term(d->zctx);
    config_free(&d->cfg);
    log_info("stopped");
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

int main(int argc, char **argv)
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
    const char *config = NULL, *command = NULL, *events = NULL, *data = NULL, *plugins = NULL,
               *check = NULL, *show = NULL;
    int sim = 0, list = 0, verbose = 0, make_safe = 0, c;
    while ((c = getopt_long(argc, argv, "hv", longopts, NULL)) != -1) {
        switch (c) {
        case O_CONFIG: config = optarg; break;
        case O_SIM: sim = 1; break;
        case O_COMMAND: command = optarg; break;
        case O_EVENTS: events = optarg; break;
        case O_DATA: data = optarg; break;
        case O_PLUGINS: plugins = optarg; break;
        case O_CHECK: check = optarg; break;
        case O_LIST: list = 1; break;
        case O_DESCRIBE: show = optarg; break;
        case O_VERSION: printf("feslad %s (API %d)\n", FESLA_VERSION, FESLA_API_VERSION); return 0;
        case 'h':
        case O_HELP: return usage(stdout, 0);
        case 'v':
        case O_VERBOSE: verbose = 1; break;
        case O_SAFE: make_safe = 1; break;
        case O_PORTS: return fesla_serial_list(stdout) < 0 ? 1 : 0;
        default: return usage(stderr, 2);
        }
    }
    if (optind != argc || (config && sim))
        return usage(stderr, 2);
    log_init(verbose);
    /* HDF5 is told before anything else not to close files itself at exit: after a write
     * error its own cleanup crashes on the file it failed to close, and a file left open is
     * readable after `h5clear -s` anyway */
    H5dont_atexit();
    static struct daemon D;
    struct daemon *d = &D;
    const char *dir = plugins ? plugins : fesla_default_plugin_dir();
    if (list || show)
        return drivers_command(dir, show);

    char err[640];
    if (config_load(&d->cfg, check ? check : sim ? NULL : config ? config : "/etc/fesla/feslad.conf",
                    err, sizeof err)) {
        fprintf(stderr, "feslad: %s\n", err);
        return 2;
    }
    const char *over[][2] = {{"command", command}, {"events", events}, {"data_dir", data},
                             {"plugin_dir", plugins}};
    for (int i = 0; i < 4; i++)
        if (over[i][1] && config_set(&d->cfg, "daemon", over[i][0], over[i][1], err, sizeof err)) {
            fprintf(stderr, "feslad: --%s: %s\n", over[i][0], err);
            return 2;
        }
    if (!plugins && d->cfg.daemon.plugin_dir[0])
        dir = d->cfg.daemon.plugin_dir;
    d->plugin_dir = dir;
    if (make_safe) {
        int failed = instrument_make_safe(&d->cfg, dir, err, sizeof err);
        if (failed)
            fprintf(stderr, "feslad: --make-safe: %d device(s) not reached: %s\n", failed, err);
        config_free(&d->cfg);
        return failed ? 1 : 0;
    }
    if (check) {
        if (instrument_check(&d->cfg, dir, err, sizeof err)) {
            fprintf(stderr, "feslad: %s\n", err);
            return 2;
        }
        printf("%s: ok\n", check);
        config_free(&d->cfg);
        return 0;
    }

    /* signals are read in the loop: every thread started below inherits the block */
    sigset_t mask;
    sigemptyset(&mask);
    sigaddset(&mask, SIGINT);
    sigaddset(&mask, SIGTERM);
    sigaddset(&mask, SIGHUP);
    pthread_sigmask(SIG_BLOCK, &mask, NULL);
    signal(SIGPIPE, SIG_IGN);
    signal(SIGXFSZ, SIG_IGN); /* a file-size limit is a write error to report, not a crash */
    d->sigfd = signalfd(-1, &mask, SFD_CLOEXEC | SFD_NONBLOCK);
    d->started_ns = fesla_now_ns();
    log_info("feslad %s starting (%s)", FESLA_VERSION, d->cfg.source);
    lock_memory(d);

    if (instrument_open(&d->in, &d->cfg, dir, err, sizeof err)) {
        log_error("%s", err);
        config_free(&d->cfg);
        return 1;
    }
    calibration_init(&d->cal, &d->cfg.calibration, d->in.camera ? d->in.camera_info.pixel_um : 0,
                     d->in.camera ? d->in.camera_info.sensor_width : 0,
                     d->in.camera ? d->in.camera_info.sensor_height : 0);
    d->zctx = zmq_ctx_new();
    d->motion_sock = zmq_socket(d->zctx, ZMQ_PAIR);
    d->planner_sock = zmq_socket(d->zctx, ZMQ_PAIR);
    zmq_bind(d->motion_sock, MOTION_EP);
    zmq_bind(d->planner_sock, PLANNER_EP);
    d->planner = planner_start(d->zctx, PLANNER_EP);
    if (!d->planner || motion_start(&d->motion, d->zctx, MOTION_EP, &d->in, &d->cfg.safety,
                                    (int)d->cfg.daemon.rt_priority)) {
        log_error("cannot start threads");
        return 1;
    }
    if (server_open(d, err, sizeof err)) {
        log_error("%s", err);
        d->stopping = 1;
        shutdown_daemon(d);
        return 1;
    }
    raise_control_priority(); /* after the threads started: they keep the default weight */
    sd_notify(0, "READY=1\nSTATUS=idle");
    log_info("ready");
    loop(d);
    shutdown_daemon(d);
    return 0;
}
