/* log.h — the daemon's log: journal-friendly lines on stderr, and the `log` event topic.
 *
 * Any thread may log. Lines go to stderr at once (with a syslog priority prefix "<N>" when
 * stderr is the journal, so journalctl shows levels); they are also queued in a small bounded
 * ring that the control thread drains into `log` events, so drivers' threads never touch the
 * event socket.
 */
#ifndef FESLAD_LOG_H
#define FESLAD_LOG_H

#include <stddef.h>
#include <syslog.h> /* LOG_ERR, LOG_WARNING, LOG_INFO, LOG_DEBUG */

void log_init(int verbose);
void logf_(int level, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
#define log_error(...) logf_(LOG_ERR, __VA_ARGS__)
#define log_warn(...) logf_(LOG_WARNING, __VA_ARGS__)
#define log_info(...) logf_(LOG_INFO, __VA_ARGS__)
#define log_debug(...) logf_(LOG_DEBUG, __VA_ARGS__)

/* Take the oldest queued line (for the `log` topic); returns 0 when the ring is empty.
 * *dropped counts lines that fell out of a full ring since the last call. */
int log_next(int *level, char *buf, size_t n, unsigned *dropped);
const char *log_level_name(int level);

#endif
