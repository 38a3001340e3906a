/* store_hdf5.c — run files as HDF5 (DESIGN §8), readable live under SWMR.
 *
 * SWMR lets a reader follow the file while it is written, but only for appends to datasets
 * that existed when SWMR writing began, and only for fixed-size types: new objects and
 * variable-length data are not safe for a concurrent reader. So every dataset is created at
 * the start, strings are fixed-length (long ones are cut at their field's size and marked),
 * and the traces are appended to one table, /trace_log (cut id plus the six columns), while the
 * run lasts; at a clean close the file is reopened outside SWMR and /traces/<id> is written
 * from it. A crash therefore loses nothing older than the last flush (run `h5clear -s` on the
 * file first), and a completed file has exactly the layout of DESIGN §8.
 *
 * Frames go in with H5Dwrite_chunk, one chunk per frame, no copy; with compression the
 * writer deflates each frame itself (zlib) and the dataset declares the deflate filter, so any
 * HDF5 reader decompresses it.
 */
#include "store.h"

#include <errno.h>
#include <hdf5.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <zlib.h>

#define STATUS_LEN 16
#define PATTERN_LEN 16384
#define REASON_LEN 320
#define TOPIC_LEN 16
#define JSON_LEN 4096
#define MODEL_CHECK_LEN 2048

struct frame_row {
    uint64_t index;
    double t_camera_s;
    int64_t t_host_ns;
    double stage_x_um, stage_y_um, stage_z_um;
    uint32_t flags;
};

struct cut_row {
    uint32_t id;
    int64_t t_start_ns, t_end_ns, frame_first, frame_last;
    char status[STATUS_LEN];
    char pattern[PATTERN_LEN];
    uint64_t pulses;
    double err_p99_um, err_max_um, coverage;
    char reason[REASON_LEN];
    int64_t pulses_counted; /* by the picker itself, -1 if it could not be read */
    double model_rms_um, model_max_um; /* the trace against the plan's model (model_check.h) */
    uint8_t model_drift;
    char model_check[MODEL_CHECK_LEN];
};

struct event_row {
    int64_t t_ns;
    char topic[TOPIC_LEN];
    char json[JSON_LEN];
};

struct store {
    char path[4096];
    hid_t file, images, frames, cuts, events, trace_log, tracks;
    hid_t t_frame, t_cut, t_event, t_track;
    int width, height, deflate;
    unsigned char *zbuf;
    size_t zcap;
    hsize_t nimages, nframes, ncuts, nevents, ntrace, ntracks;
    struct frame_row *fbuf;
    size_t nfbuf, fcap;
    struct event_row *ebuf;
    size_t nebuf, ecap;
    uint32_t *cut_ids;
    size_t ncut_ids;
    int failed;
};

/* The innermost message on HDF5's error stack: for I/O failures it quotes the system's error
 * ("error message = 'No space left on device'"), which is what a user needs to read. */
static herr_t walk(unsigned n, const H5E_error2_t *e, void *data)
{
    char *out = data;
    if (n > 0 || !e->desc)
        return 0;
    const char *m = strstr(e->desc, "error message = '");
    if (m) {
        m += strlen("error message = '");
        const char *end = strchr(m, '\'');
        snprintf(out, 256, "%.*s", end ? (int)(end - m) : 200, m);
    } else {
        snprintf(out, 256, "%s (%s)", e->desc, e->func_name ? e->func_name : "?");
    }
    return 0;
}

static int h5fail(struct store *s, char *err, size_t n, const char *what)
{
    char detail[256] = "";
    H5Ewalk2(H5E_DEFAULT, H5E_WALK_UPWARD, walk, detail);
    H5Eclear2(H5E_DEFAULT);
    snprintf(err, n, "%s: %s: %s", s->path, what, detail[0] ? detail : "HDF5 error");
    s->failed = 1;
    return -1;
}

static hid_t string_type(size_t len)
{
    hid_t t = H5Tcopy(H5T_C_S1);
    H5Tset_size(t, len);
    H5Tset_strpad(t, H5T_STR_NULLTERM);
    H5Tset_cset(t, H5T_CSET_UTF8);
    return t;
}

static hid_t frame_type(void)
{
    hid_t t = H5Tcreate(H5T_COMPOUND, sizeof(struct frame_row));
    H5Tinsert(t, "index", HOFFSET(struct frame_row, index), H5T_NATIVE_UINT64);
    H5Tinsert(t, "t_camera_s", HOFFSET(struct frame_row, t_camera_s), H5T_NATIVE_DOUBLE);
    H5Tinsert(t, "t_host_ns", HOFFSET(struct frame_row, t_host_ns), H5T_NATIVE_INT64);
    H5Tinsert(t, "stage_x_um", HOFFSET(struct frame_row, stage_x_um), H5T_NATIVE_DOUBLE);
    H5Tinsert(t, "stage_y_um", HOFFSET(struct frame_row, stage_y_um), H5T_NATIVE_DOUBLE);
    H5Tinsert(t, "stage_z_um", HOFFSET(struct frame_row, stage_z_um), H5T_NATIVE_DOUBLE);
    H5Tinsert(t, "flags", HOFFSET(struct frame_row, flags), H5T_NATIVE_UINT32);
    return t;
}

static hid_t cut_type(void)
{
    hid_t t = H5Tcreate(H5T_COMPOUND, sizeof(struct cut_row));
    hid_t s16 = string_type(STATUS_LEN), sp = string_type(PATTERN_LEN), sr = string_type(REASON_LEN);
    H5Tinsert(t, "id", HOFFSET(struct cut_row, id), H5T_NATIVE_UINT32);
    H5Tinsert(t, "t_start_ns", HOFFSET(struct cut_row, t_start_ns), H5T_NATIVE_INT64);
    H5Tinsert(t, "t_end_ns", HOFFSET(struct cut_row, t_end_ns), H5T_NATIVE_INT64);
    H5Tinsert(t, "frame_first", HOFFSET(struct cut_row, frame_first), H5T_NATIVE_INT64);
    H5Tinsert(t, "frame_last", HOFFSET(struct cut_row, frame_last), H5T_NATIVE_INT64);
    H5Tinsert(t, "status", HOFFSET(struct cut_row, status), s16);
    H5Tinsert(t, "pattern", HOFFSET(struct cut_row, pattern), sp);
    H5Tinsert(t, "pulses", HOFFSET(struct cut_row, pulses), H5T_NATIVE_UINT64);
    H5Tinsert(t, "err_p99_um", HOFFSET(struct cut_row, err_p99_um), H5T_NATIVE_DOUBLE);
    H5Tinsert(t, "err_max_um", HOFFSET(struct cut_row, err_max_um), H5T_NATIVE_DOUBLE);
    H5Tinsert(t, "coverage", HOFFSET(struct cut_row, coverage), H5T_NATIVE_DOUBLE);
    H5Tinsert(t, "reason", HOFFSET(struct cut_row, reason), sr);
    H5Tinsert(t, "pulses_counted", HOFFSET(struct cut_row, pulses_counted), H5T_NATIVE_INT64);
    hid_t sm = string_type(MODEL_CHECK_LEN);
    H5Tinsert(t, "model_rms_um", HOFFSET(struct cut_row, model_rms_um), H5T_NATIVE_DOUBLE);
    H5Tinsert(t, "model_max_um", HOFFSET(struct cut_row, model_max_um), H5T_NATIVE_DOUBLE);
    H5Tinsert(t, "model_drift", HOFFSET(struct cut_row, model_drift), H5T_NATIVE_UINT8);
    H5Tinsert(t, "model_check", HOFFSET(struct cut_row, model_check), sm);
    H5Tclose(s16), H5Tclose(sp), H5Tclose(sr), H5Tclose(sm);
    return t;
}

static hid_t event_type(void)
{
    hid_t t = H5Tcreate(H5T_COMPOUND, sizeof(struct event_row));
    hid_t st = string_type(TOPIC_LEN), sj = string_type(JSON_LEN);
    H5Tinsert(t, "t_ns", HOFFSET(struct event_row, t_ns), H5T_NATIVE_INT64);
    H5Tinsert(t, "topic", HOFFSET(struct event_row, topic), st);
    H5Tinsert(t, "json", HOFFSET(struct event_row, json), sj);
    H5Tclose(st), H5Tclose(sj);
    return t;
}

/* /tracks: struct store_track as it is in memory (tracker.c makes the rows). */
static hid_t track_type(void)
{
    hid_t t = H5Tcreate(H5T_COMPOUND, sizeof(struct store_track));
#define F(name, type) H5Tinsert(t, #name, HOFFSET(struct store_track, name), type)
    F(frame, H5T_NATIVE_UINT64), F(t_s, H5T_NATIVE_DOUBLE), F(t_ns, H5T_NATIVE_INT64);
    F(target, H5T_NATIVE_UINT8), F(found, H5T_NATIVE_UINT8), F(moving, H5T_NATIVE_UINT8);
    F(x_um, H5T_NATIVE_DOUBLE), F(y_um, H5T_NATIVE_DOUBLE), F(z_um, H5T_NATIVE_DOUBLE);
    F(u_px, H5T_NATIVE_DOUBLE), F(v_px, H5T_NATIVE_DOUBLE);
    F(vx_um_s, H5T_NATIVE_DOUBLE), F(vy_um_s, H5T_NATIVE_DOUBLE);
    F(signal, H5T_NATIVE_DOUBLE), F(sigma_um, H5T_NATIVE_DOUBLE);
    F(amplitude_um, H5T_NATIVE_DOUBLE), F(period_s, H5T_NATIVE_DOUBLE), F(phase_deg, H5T_NATIVE_DOUBLE);
#undef F
    return t;
}

static hid_t table(hid_t file, const char *name, hid_t type, int rank, const hsize_t *dims,
                   const hsize_t *chunk, int deflate)
{
    hsize_t cur[3], max[3];
    for (int i = 0; i < rank; i++) {
        cur[i] = i == 0 ? 0 : dims[i];
        max[i] = i == 0 ? H5S_UNLIMITED : dims[i];
    }
    hid_t sp = H5Screate_simple(rank, cur, max);
    hid_t dcpl = H5Pcreate(H5P_DATASET_CREATE);
    H5Pset_chunk(dcpl, rank, chunk);
    if (deflate)
        H5Pset_deflate(dcpl, (unsigned)deflate);
    hid_t d = H5Dcreate2(file, name, type, sp, H5P_DEFAULT, dcpl, H5P_DEFAULT);
    H5Pclose(dcpl);
    H5Sclose(sp);
    return d;
}

static int root_attr(hid_t file, const char *name, const char *value)
{
    if (!value)
        value = "";
    hid_t t = string_type(strlen(value) + 1);
    hid_t sp = H5Screate(H5S_SCALAR);
    hid_t a = H5Acreate2(file, name, t, sp, H5P_DEFAULT, H5P_DEFAULT);
    herr_t rc = a < 0 ? -1 : H5Awrite(a, t, value);
    if (a >= 0)
        H5Aclose(a);
    H5Sclose(sp);
    H5Tclose(t);
    return rc < 0 ? -1 : 0;
}

/* Append rows to a 1-D (or N x k) table. */
static int append(hid_t d, hsize_t *count, hid_t type, const void *rows, hsize_t n, int cols)
{
    if (n == 0)
        return 0;
    hsize_t dims[2] = {*count + n, (hsize_t)cols};
    if (H5Dset_extent(d, dims) < 0)
        return -1;
    hid_t fs = H5Dget_space(d);
    hsize_t start[2] = {*count, 0}, cnt[2] = {n, (hsize_t)cols};
    H5Sselect_hyperslab(fs, H5S_SELECT_SET, start, NULL, cnt, NULL);
    hid_t ms = H5Screate_simple(cols > 1 ? 2 : 1, cnt, NULL);
    herr_t rc = H5Dwrite(d, type, ms, fs, H5P_DEFAULT, rows);
    H5Sclose(ms);
    H5Sclose(fs);
    if (rc < 0)
        return -1;
    *count += n;
    return 0;
}

/* Overwrite row k of a 1-D table (a running cut's row, updated when it ends). */
static int put_row(hid_t d, hsize_t k, hid_t type, const void *row)
{
    hid_t fs = H5Dget_space(d);
    hsize_t start[1] = {k}, cnt[1] = {1};
    H5Sselect_hyperslab(fs, H5S_SELECT_SET, start, NULL, cnt, NULL);
    hid_t ms = H5Screate_simple(1, cnt, NULL);
    herr_t rc = H5Dwrite(d, type, ms, fs, H5P_DEFAULT, row);
    H5Sclose(ms);
    H5Sclose(fs);
    return rc < 0 ? -1 : 0;
}

static int h5_open(struct store **out, const char *path, const struct store_info *info, char *err,
                   size_t n)
{
    H5Eset_auto2(H5E_DEFAULT, NULL, NULL); /* errors are reported, not printed */
    struct store *s = calloc(1, sizeof *s);
    if (!s) {
        snprintf(err, n, "out of memory");
        return -1;
    }
    snprintf(s->path, sizeof s->path, "%s", path);
    s->width = info->width, s->height = info->height;
    s->images = s->frames = s->cuts = s->events = s->trace_log = s->tracks = s->file = -1;
    hid_t fapl = H5Pcreate(H5P_FILE_ACCESS);
    H5Pset_libver_bounds(fapl, H5F_LIBVER_LATEST, H5F_LIBVER_LATEST);
    s->file = H5Fcreate(path, H5F_ACC_EXCL, H5P_DEFAULT, fapl);
    H5Pclose(fapl);
    if (s->file < 0) {
        h5fail(s, err, n, "cannot create");
        free(s);
        return -1;
    }
    s->t_frame = frame_type(), s->t_cut = cut_type(), s->t_event = event_type();
    s->t_track = track_type();
    hsize_t idims[3] = {0, (hsize_t)info->height, (hsize_t)info->width};
    hsize_t ichunk[3] = {1, (hsize_t)info->height, (hsize_t)info->width};
    s->deflate = info->deflate;
    s->images = table(s->file, "images", H5T_NATIVE_UINT16, 3, idims, ichunk, info->deflate);
    hsize_t one[1] = {0}, c256[1] = {256}, c16[1] = {16}, c64[1] = {64};
    s->frames = table(s->file, "frames", s->t_frame, 1, one, c256, 0);
    s->cuts = table(s->file, "cuts", s->t_cut, 1, one, c16, 0);
    s->events = table(s->file, "events", s->t_event, 1, one, c64, 0);
    s->tracks = table(s->file, "tracks", s->t_track, 1, one, c256, 0);
    hsize_t tdims[2] = {0, 7}, tchunk[2] = {4096, 7};
    s->trace_log = table(s->file, "trace_log", H5T_NATIVE_DOUBLE, 2, tdims, tchunk, 0);
    hid_t g = H5Gcreate2(s->file, "traces", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    int bad = s->images < 0 || s->frames < 0 || s->cuts < 0 || s->events < 0 || s->tracks < 0 ||
              s->trace_log < 0 || g < 0;
    if (g >= 0)
        H5Gclose(g);
    char units[256];
    snprintf(units, sizeof units,
             "{\"pixel_um\": %.9g, \"exposure_s\": %.9g, \"interval_s\": %.9g, \"em_gain\": %.9g, "
             "\"binning\": %d, \"roi\": [%d, %d, %d, %d], \"trace_columns\": [\"t_s\", \"x_um\", "
             "\"y_um\", \"z_um\", \"gate\", \"shutter\"]}",
             info->pixel_um, info->exposure_s, info->interval_s, info->em_gain, info->binning,
             info->roi[0], info->roi[1], info->roi[2], info->roi[3]);
    bad = bad || root_attr(s->file, "fesla_version", info->fesla_version) ||
          root_attr(s->file, "config", info->config_json) ||
          root_attr(s->file, "calibration", info->calibration_json) ||
          root_attr(s->file, "acquisition", units);
    if (bad || H5Fstart_swmr_write(s->file) < 0) {
        h5fail(s, err, n, "cannot lay out the file");
        int64_t b;
        store_hdf5.close(s, &b, err + strlen(err), 0);
        return -1;
    }
    *out = s;
    return 0;
}

static int flush_rows(struct store *s)
{
    if (append(s->frames, &s->nframes, s->t_frame, s->fbuf, s->nfbuf, 1) ||
        append(s->events, &s->nevents, s->t_event, s->ebuf, s->nebuf, 1))
        return -1;
    s->nfbuf = s->nebuf = 0;
    return 0;
}

static int h5_frame(struct store *s, const struct store_frame *f, char *err, size_t n)
{
    if (s->failed)
        return -1;
    hsize_t dims[3] = {s->nimages + 1, (hsize_t)s->height, (hsize_t)s->width};
    hsize_t off[3] = {s->nimages, 0, 0};
    size_t raw = (size_t)s->width * s->height * 2, size = raw;
    const void *chunk = f->pixels;
    if (s->deflate) {
        uLongf zl = compressBound(raw);
        if (zl > s->zcap) {
            unsigned char *z = realloc(s->zbuf, zl);
            if (!z)
                return h5fail(s, err, n, "out of memory");
            s->zbuf = z, s->zcap = zl;
        }
        if (compress2(s->zbuf, &zl, (const Bytef *)f->pixels, raw, s->deflate) != Z_OK)
            return h5fail(s, err, n, "compressing a frame");
        chunk = s->zbuf, size = zl;
    }
    if (H5Dset_extent(s->images, dims) < 0 ||
        H5Dwrite_chunk(s->images, H5P_DEFAULT, 0, off, size, chunk) < 0)
        return h5fail(s, err, n, "writing a frame");
    s->nimages++;
    if (s->nfbuf == s->fcap) {
        size_t cap = s->fcap ? 2 * s->fcap : 256;
        struct frame_row *b = realloc(s->fbuf, cap * sizeof *b);
        if (!b)
            return h5fail(s, err, n, "out of memory");
        s->fbuf = b, s->fcap = cap;
    }
    s->fbuf[s->nfbuf++] = (struct frame_row){f->index, f->t_camera_s, f->t_host_ns, f->stage_um[0],
                                             f->stage_um[1], f->stage_um[2], f->flags};
    return 0;
}

/* Copy into a fixed field; a string that does not fit ends in "..." rather than mid-way. */
static void fit(char *dst, size_t size, const char *src)
{
    if (!src)
        src = "";
    size_t len = strlen(src);
    if (len < size) {
        memcpy(dst, src, len + 1);
        return;
    }
    size_t k = size - 4;
    while (k > 0 && ((unsigned char)src[k] & 0xC0) == 0x80) /* not inside a UTF-8 sequence */
        k--;
    memcpy(dst, src, k);
    memcpy(dst + k, "...", 4);
}

static int h5_cut(struct store *s, const struct store_cut *c, char *err, size_t n)
{
    if (s->failed)
        return -1;
    struct cut_row *r = calloc(1, sizeof *r);
    if (!r)
        return h5fail(s, err, n, "out of memory");
    r->id = c->id;
    r->t_start_ns = c->t_start_ns, r->t_end_ns = c->t_end_ns;
    r->frame_first = c->frame_first, r->frame_last = c->frame_last;
    fit(r->status, sizeof r->status, c->status);
    fit(r->pattern, sizeof r->pattern, c->pattern_json);
    fit(r->reason, sizeof r->reason, c->reason);
    r->pulses = c->pulses;
    r->pulses_counted = c->pulses_counted;
    r->err_p99_um = c->err_p99_um, r->err_max_um = c->err_max_um, r->coverage = c->coverage;
    r->model_rms_um = c->model_rms_um, r->model_max_um = c->model_max_um;
    r->model_drift = (uint8_t)c->model_drift;
    fit(r->model_check, sizeof r->model_check, c->model_check_json ? c->model_check_json : "null");
    size_t row = 0;
    while (row < s->ncut_ids && s->cut_ids[row] != c->id)
        row++;
    int known = row < s->ncut_ids;
    int rc = known ? put_row(s->cuts, row, s->t_cut, r) : append(s->cuts, &s->ncuts, s->t_cut, r, 1, 1);
    free(r);
    if (rc)
        return h5fail(s, err, n, "writing a cut");
    size_t from = c->running || c->trace_from > c->ntrace ? 0 : c->trace_from, m = c->ntrace - from;
    double(*rows)[7] = malloc((m ? m : 1) * sizeof *rows);
    if (!rows)
        return h5fail(s, err, n, "out of memory");
    for (size_t i = 0; i < m; i++) {
        rows[i][0] = c->id;
        memcpy(&rows[i][1], c->trace[from + i], 6 * sizeof(double));
    }
    rc = append(s->trace_log, &s->ntrace, H5T_NATIVE_DOUBLE, rows, m, 7);
    free(rows);
    if (rc)
        return h5fail(s, err, n, "writing a trace");
    if (known)
        return 0;
    uint32_t *ids = realloc(s->cut_ids, (s->ncut_ids + 1) * sizeof *ids);
    if (ids) {
        s->cut_ids = ids;
        s->cut_ids[s->ncut_ids++] = c->id;
    }
    return 0;
}

static int h5_event(struct store *s, int64_t t_ns, const char *topic, const char *json, char *err,
                    size_t n)
{
    if (s->failed)
        return -1;
    if (s->nebuf == s->ecap) {
        size_t cap = s->ecap ? 2 * s->ecap : 64;
        struct event_row *b = realloc(s->ebuf, cap * sizeof *b);
        if (!b)
            return h5fail(s, err, n, "out of memory");
        s->ebuf = b, s->ecap = cap;
    }
    struct event_row *r = &s->ebuf[s->nebuf++];
    memset(r, 0, sizeof *r);
    r->t_ns = t_ns;
    fit(r->topic, sizeof r->topic, topic);
    fit(r->json, sizeof r->json, json);
    return 0;
}

static int h5_track(struct store *s, const struct store_track *rows, size_t k, char *err, size_t n)
{
    if (s->failed)
        return -1;
    if (append(s->tracks, &s->ntracks, s->t_track, rows, k, 1))
        return h5fail(s, err, n, "writing /tracks");
    return 0;
}

static int h5_flush(struct store *s, char *err, size_t n)
{
    if (s->failed)
        return -1;
    if (flush_rows(s) || H5Fflush(s->file, H5F_SCOPE_GLOBAL) < 0)
        return h5fail(s, err, n, "flushing");
    return 0;
}

/* Outside SWMR: /traces/<id> from /trace_log, the layout of DESIGN §8. */
static int write_traces(struct store *s)
{
    if (!s->ncut_ids)
        return 0;
    hid_t f = H5Fopen(s->path, H5F_ACC_RDWR, H5P_DEFAULT);
    if (f < 0)
        return -1;
    hid_t d = H5Dopen2(f, "trace_log", H5P_DEFAULT);
    hid_t sp = H5Dget_space(d);
    hsize_t dims[2];
    H5Sget_simple_extent_dims(sp, dims, NULL);
    H5Sclose(sp);
    double(*all)[7] = malloc((dims[0] ? dims[0] : 1) * sizeof *all);
    int rc = all && H5Dread(d, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, all) >= 0 ? 0 : -1;
    H5Dclose(d);
    for (size_t c = 0; !rc && c < s->ncut_ids; c++) {
        hsize_t m = 0;
        for (hsize_t i = 0; i < dims[0]; i++)
            m += (uint32_t)all[i][0] == s->cut_ids[c];
        double(*t)[6] = malloc((m ? m : 1) * sizeof *t);
        if (!t) {
            rc = -1;
            break;
        }
        hsize_t k = 0;
        for (hsize_t i = 0; i < dims[0]; i++)
            if ((uint32_t)all[i][0] == s->cut_ids[c])
                memcpy(t[k++], &all[i][1], sizeof t[0]);
        char name[64];
        snprintf(name, sizeof name, "traces/%u", s->cut_ids[c]);
        hsize_t td[2] = {m, 6};
        hid_t ts = H5Screate_simple(2, td, NULL);
        hid_t ds = H5Dcreate2(f, name, H5T_NATIVE_DOUBLE, ts, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
        if (ds < 0 || (m && H5Dwrite(ds, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, t) < 0))
            rc = -1;
        if (ds >= 0)
            H5Dclose(ds);
        H5Sclose(ts);
        free(t);
    }
    free(all);
    if (H5Fclose(f) < 0)
        rc = -1;
    return rc;
}

static int h5_close(struct store *s, int64_t *bytes, char *err, size_t n)
{
    int rc = 0;
    if (!s->failed && flush_rows(s))
        rc = h5fail(s, err, n, "writing the last rows");
    hid_t *ids[] = {&s->images, &s->frames, &s->cuts, &s->events, &s->trace_log, &s->tracks};
    for (int i = 0; i < 6; i++)
        if (*ids[i] >= 0)
            H5Dclose(*ids[i]);
    H5Tclose(s->t_frame), H5Tclose(s->t_cut), H5Tclose(s->t_event), H5Tclose(s->t_track);
    if (s->file >= 0 && H5Fclose(s->file) < 0 && !rc)
        rc = h5fail(s, err, n, "closing");
    if (!s->failed && write_traces(s) < 0 && !rc)
        rc = h5fail(s, err, n, "writing /traces");
    H5Eclear2(H5E_DEFAULT);
    struct stat st;
    *bytes = stat(s->path, &st) == 0 ? (int64_t)st.st_size : 0;
    free(s->fbuf);
    free(s->ebuf);
    free(s->cut_ids);
    free(s->zbuf);
    free(s);
    return rc;
}

const struct store_ops store_hdf5 = {"hdf5", ".h5", h5_open, h5_frame, h5_cut, h5_event, h5_track,
                                     h5_flush, h5_close};
