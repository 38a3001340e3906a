/* daemon.c — the daemon's life: open (devices, threads, sockets, subsystems), the control
 * loop's turns, and a close that makes the beam safe before anything else.
 *
 * The loop waits on the command socket, the motion and planner threads' sockets, the ZAP
 * handler and whatever subsystems watch (daemon_watch), at most a few milliseconds at a
 * time, then lets the supervisor and every subsystem look at the clock. A burst of clients is
 * served 64 requests at a time, taking turns with everything else. Control thread.
 */
#include "feslad.h"

#include "fesla-driver-util.h"
#include "log.h"

#include <errno.h>
#include <malloc.h>
#include <stdio.h>
#include <string.h>
#include <zmq.h>

#define MOTION_EP "inproc://fesla-motion"
#define PLANNER_EP "inproc://fesla-planner"

int daemon_send_ptr(void *sock, const void *ptr)
{
    return zmq_send(sock, &ptr, sizeof ptr, 0) == (int)sizeof ptr ? 0 : -1;
}

int daemon_watch(struct daemon *d, void *sock, int fd, void (*fn)(struct daemon *d, void *ctx),
                 void *ctx)
{
    if (d->nwatch == (int)(sizeof d->watch / sizeof d->watch[0]))
        return -1;
    d->watch[d->nwatch].sock = sock;
    d->watch[d->nwatch].fd = fd;
    d->watch[d->nwatch].fn = fn;
    d->watch[d->nwatch].ctx = ctx;
    d->nwatch++;
    return 0;
}

void daemon_unwatch(struct daemon *d, void *sock, int fd)
{
    for (int i = 0; i < d->nwatch; i++)
        if (d->watch[i].sock == sock && (sock || d->watch[i].fd == fd)) {
            memmove(&d->watch[i], &d->watch[i + 1], (size_t)(d->nwatch - i - 1) * sizeof d->watch[0]);
            d->nwatch--;
            return;
        }
}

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
            jobs_started(d, m.job);
            break;
        case MSG_CUT_PROGRESS:
            jobs_progress(d, m.job, (const double(*)[6])m.rows, m.nrows);
            free(m.rows);
            break;
        case MSG_JOB_DONE:
            jobs_finished(d, m.job);
            break;
        }
    }
}

static void on_planner(struct daemon *d)
{
    struct plan_request *q;
    while (zmq_recv(d->planner_sock, &q, sizeof q, ZMQ_DONTWAIT) == (int)sizeof q)
        q->done(d, q);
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

int daemon_open(struct daemon *d, char *err, size_t n)
{
    d->started_ns = fesla_now_ns();
    /* waves and plans are large and short-lived: a fixed threshold keeps them in their own
     * mappings, returned to the system when freed, instead of glibc raising it after the first
     * free and leaving the heap at its high-water mark */
    mallopt(M_MMAP_THRESHOLD, 256 * 1024);
    if (instrument_open(&d->in, &d->cfg, d->plugin_dir, err, n))
        return -1;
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
        snprintf(err, n, "cannot start threads");
        return -1; /* a daemon that cannot start its threads exits at once */
    }
    d->motion.started = 1;
    /* ready means ready: the devices have been read once (a slow link answers in its time) */
    for (int64_t until = fesla_now_ns() + 30000000000LL; !d->have_snap && fesla_now_ns() < until;) {
        zmq_pollitem_t it = {d->motion_sock, 0, ZMQ_POLLIN, 0};
        zmq_poll(&it, 1, 20);
        on_motion(d);
    }
    if (server_open(d, err, n) || subsystems_start(d, err, n)) {
        daemon_close(d);
        return -1;
    }
    return 0;
}

void daemon_turn(struct daemon *d, int timeout_ms)
{
    zmq_pollitem_t it[16] = {
        {d->cmd, 0, ZMQ_POLLIN, 0},
        {d->motion_sock, 0, ZMQ_POLLIN, 0},
        {d->planner_sock, 0, ZMQ_POLLIN, 0},
        {d->zap, 0, ZMQ_POLLIN, 0},
    };
    int n = d->zap ? 4 : 3;
    for (int i = 0; i < d->nwatch; i++)
        it[n++] = (zmq_pollitem_t){d->watch[i].sock, d->watch[i].fd, ZMQ_POLLIN, 0};
    if (zmq_poll(it, n, timeout_ms) < 0 && zmq_errno() != EINTR)
        return;
    if (d->zap && (it[3].revents & ZMQ_POLLIN))
        auth_handle(&d->auth, d->zap);
    for (int i = 0, base = d->zap ? 4 : 3; i < d->nwatch && base + i < n; i++)
        if (it[base + i].revents & ZMQ_POLLIN)
            d->gen++, d->watch[i].fn(d, d->watch[i].ctx);
    if (it[1].revents & ZMQ_POLLIN) /* whatever arrives may change what status says */
        d->gen++, on_motion(d);
    if (it[2].revents & ZMQ_POLLIN)
        d->gen++, on_planner(d);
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
    subsystems_tick(d);
    drain_log(d);
}

/* Beam first, then finish the running job, then take everything down. */
void daemon_close(struct daemon *d)
{
    supervisor_abort(d, ABORT_EXIT);
    instrument_beam_safe(&d->in);
    if (d->in.stage)
        d->in.stage->ops->safe(d->in.stage);
    int64_t until = fesla_now_ns() + 3000000000LL;
    while (d->job && d->motion.started && fesla_now_ns() < until) {
        zmq_pollitem_t it = {d->motion_sock, 0, ZMQ_POLLIN, 0};
        zmq_poll(&it, 1, 20);
        on_motion(d);
    }
    if (d->job)
        log_error("the motion thread did not finish its job in 3 s; leaving anyway (beam safe)");
    if (d->motion.started) {
        motion_stop(&d->motion);
        on_motion(d);
        d->motion.started = 0;
    }
    if (d->planner) {
        const void *stop = NULL;
        zmq_send(d->planner_sock, &stop, sizeof stop, 0);
        planner_stop(d->planner);
        on_planner(d);
        d->planner = NULL;
    }
    subsystems_stop(d); /* the protocol ends, the run file is closed with everything so far */
    free(d->status_cache.text);
    d->status_cache.text = NULL;
    pending_free_all(&d->pending);
    server_close(d);
    if (d->motion_sock)
        zmq_close(d->motion_sock);
    if (d->planner_sock)
        zmq_close(d->planner_sock);
    d->motion_sock = d->planner_sock = NULL;
    instrument_close(&d->in);
    if (d->zctx)
        zmq_ctx_term(d->zctx);
    d->zctx = NULL;
    config_free(&d->cfg);
    log_info("stopped");
}
