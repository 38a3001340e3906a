/* trail.c — the stage's recent positions (see trail.h). */
#include "trail.h"

void trail_add(struct trail *tr, int64_t t_ns, const double um[3], int rest)
{
    unsigned long long n = atomic_load_explicit(&tr->n, memory_order_relaxed);
    if (n && t_ns <= tr->e[(n - 1) % TRAIL_N].t_ns)
        return; /* a snapshot older than the trace already written: out of order */
    tr->e[n % TRAIL_N].t_ns = t_ns;
    for (int k = 0; k < 3; k++)
        tr->e[n % TRAIL_N].um[k] = um[k];
    tr->e[n % TRAIL_N].rest = rest;
    atomic_store_explicit(&tr->n, n + 1, memory_order_release);
}

void trail_depart(struct trail *tr, int64_t t_ns)
{
    unsigned long long n = atomic_load_explicit(&tr->n, memory_order_relaxed);
    if (n && tr->e[(n - 1) % TRAIL_N].rest) {
        double um[3];
        for (int k = 0; k < 3; k++)
            um[k] = tr->e[(n - 1) % TRAIL_N].um[k];
        trail_add(tr, t_ns, um, 0);
    }
}

int trail_behind(const struct trail *tr, int64_t t_ns)
{
    unsigned long long n = atomic_load_explicit(&tr->n, memory_order_acquire);
    return n && !tr->e[(n - 1) % TRAIL_N].rest && tr->e[(n - 1) % TRAIL_N].t_ns < t_ns;
}

int trail_at(const struct trail *tr, int64_t t_ns, int64_t max_gap_ns, double out[3])
{
    unsigned long long n = atomic_load_explicit(&tr->n, memory_order_acquire);
    /* only the newer half is searched: the writer would have to write half a ring's worth
     * while we read before it could touch an entry we look at */
    unsigned long long lo = n > TRAIL_N / 2 ? n - TRAIL_N / 2 : 0;
    if (n == lo || t_ns < tr->e[lo % TRAIL_N].t_ns)
        return -1;
    unsigned long long a = lo, b = n; /* the first entry at or after t_ns */
    while (a < b) {
        unsigned long long mid = a + (b - a) / 2;
        if (tr->e[mid % TRAIL_N].t_ns < t_ns)
            a = mid + 1;
        else
            b = mid;
    }
    double got[3];
    if (a == n) { /* after the last entry: at rest since, or moving but only just */
        if (!tr->e[(n - 1) % TRAIL_N].rest && t_ns - tr->e[(n - 1) % TRAIL_N].t_ns > max_gap_ns)
            return -1;
        for (int k = 0; k < 3; k++)
            got[k] = tr->e[(n - 1) % TRAIL_N].um[k];
    } else if (tr->e[a % TRAIL_N].t_ns == t_ns) {
        for (int k = 0; k < 3; k++)
            got[k] = tr->e[a % TRAIL_N].um[k];
    } else if (tr->e[(a - 1) % TRAIL_N].rest) { /* at rest until the next entry */
        for (int k = 0; k < 3; k++)
            got[k] = tr->e[(a - 1) % TRAIL_N].um[k];
    } else { /* lo < a < n: between two entries of motion */
        int64_t t0 = tr->e[(a - 1) % TRAIL_N].t_ns, t1 = tr->e[a % TRAIL_N].t_ns;
        if (t1 - t0 > 2 * max_gap_ns)
            return -1; /* a hole in the trail (the stage was not read): no guessing across it */
        double f = (double)(t_ns - t0) / (double)(t1 - t0);
        for (int k = 0; k < 3; k++)
            got[k] = tr->e[(a - 1) % TRAIL_N].um[k] + f * (tr->e[a % TRAIL_N].um[k] - tr->e[(a - 1) % TRAIL_N].um[k]);
    }
    if (atomic_load_explicit(&tr->n, memory_order_acquire) - lo >= TRAIL_N)
        return -1; /* the writer came round while we read */
    for (int k = 0; k < 3; k++)
        out[k] = got[k];
    return 0;
}
