/* store_tiff.c — run files as OME-TIFF (BigTIFF, one page per frame) with a JSON-lines sidecar.
 *
 * The OME-XML lives in the first page's ImageDescription, which must describe every frame,
 * but the frame count is known only at the end. So the first page reserves room for it: a
 * valid placeholder padded with spaces. At close the final XML, with SizeT and one Plane per
 * frame (time, exposure, stage position) when they fit, is written over it in place. The
 * reservation follows the expected frame count; if the planes do not fit, they are left out
 * and the sidecar carries them. libtiff links every page into the chain as it is written,
 * so a file that never closes is still a readable multi-page TIFF.
 *
 * The sidecar `<name>.events.jsonl` holds the same frames, cuts (with their traces) and
 * events records as the HDF5 layout, one JSON object per line, flushed with the file.
 *
 * Every cut is also an OME ROI (so Fiji and napari show it): one Polyline per beam-on run
 * through where its delivered pulses appear in the image (outline.h, in this file's pixels),
 * linked to a MapAnnotation with the cut's record (id, status, pulses, p99, coverage, frames,
 * reason). They go into the final XML in a room of their own (ROI_BYTES); cuts that do not fit
 * are left out of the XML (never of the sidecar).
 */
#include "store.h"

#include <errno.h>
#include <stdarg.h>
#include <fcntl.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <tiffio.h>
#include <time.h>
#include <unistd.h>

#define PLANE_BYTES 200   /* room per Plane element */
#define ROI_BYTES 393216  /* room for the cuts' ROIs and annotations */

struct roi {
    char *xml;        /* <ROI> */
    char *ann;        /* <MapAnnotation> */
    uint32_t id;
};

struct plane {
    double t, exposure, x, y, z;
};

struct store {
    char path[4096], sidecar[4096];
    TIFF *tif;
    FILE *side;
    struct store_info info;
    char created[32];
    size_t reserved;          /* ImageDescription bytes, NUL included */
    struct plane *planes;
    size_t nplanes, cap;
    double t0;
    int failed;
    char name[256];
    struct roi *rois;
    size_t nrois;
};

static int fail(struct store *s, char *err, size_t n, const char *what)
{
    snprintf(err, n, "%s: %s: %s", s->path, what, errno ? strerror(errno) : "write failed");
    s->failed = 1;
    return -1;
}

/* Append to buf (n bytes) at *k; *k always grows by the full length, so a call with too
 * small a buffer still says how much was needed. */
static void app(char *buf, size_t n, size_t *k, const char *fmt, ...) __attribute__((format(printf, 4, 5)));
static void app(char *buf, size_t n, size_t *k, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    int w = vsnprintf(*k < n ? buf + *k : NULL, *k < n ? n - *k : 0, fmt, ap);
    va_end(ap);
    *k += w > 0 ? (size_t)w : 0;
}

/* The OME-XML for `frames` frames; with_planes adds one Plane each, and the first nrois cuts
 * their ROIs. Returns its length (which may exceed n: then buf holds a truncated copy and must
 * not be used). */
static size_t ome_xml(const struct store *s, char *buf, size_t n, size_t frames, int with_planes,
                      size_t nrois)
{
    const struct store_info *i = &s->info;
    size_t k = 0;
    if (!frames)
        frames = 1;
    app(buf, n, &k,
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>"
        "<OME xmlns=\"http://www.openmicroscopy.org/Schemas/OME/2016-06\" "
        "xmlns:xsi=\"http://www.w3.org/2001/XMLSchema-instance\" "
        "xsi:schemaLocation=\"http://www.openmicroscopy.org/Schemas/OME/2016-06 "
        "http://www.openmicroscopy.org/Schemas/OME/2016-06/ome.xsd\" Creator=\"fesla %s\">"
        "<Image ID=\"Image:0\" Name=\"%s\"><AcquisitionDate>%s</AcquisitionDate>"
        "<Pixels ID=\"Pixels:0\" DimensionOrder=\"XYZCT\" Type=\"uint16\" SignificantBits=\"16\" "
        "BigEndian=\"false\" Interleaved=\"false\" SizeX=\"%d\" SizeY=\"%d\" SizeZ=\"1\" "
        "SizeC=\"1\" SizeT=\"%zu\" PhysicalSizeX=\"%.6g\" PhysicalSizeY=\"%.6g\" "
        "TimeIncrement=\"%.6g\">"
        "<Channel ID=\"Channel:0:0\" SamplesPerPixel=\"1\"><LightPath/></Channel>"
        "<TiffData IFD=\"0\" PlaneCount=\"%zu\"/>",
        i->fesla_version ? i->fesla_version : "", s->name, s->created, i->width, i->height, frames,
        i->pixel_um, i->pixel_um, i->interval_s, frames);
    for (size_t p = 0; with_planes && p < s->nplanes; p++) {
        const struct plane *q = &s->planes[p];
        app(buf, n, &k, "<Plane TheZ=\"0\" TheC=\"0\" TheT=\"%zu\" DeltaT=\"%.6f\" ExposureTime=\"%.6g\"", p,
            q->t, q->exposure);
        if (isfinite(q->x) && isfinite(q->y) && isfinite(q->z)) /* a camera that knows the stage */
            app(buf, n, &k, " PositionX=\"%.6f\" PositionY=\"%.6f\" PositionZ=\"%.6f\"", q->x, q->y, q->z);
        app(buf, n, &k, "/>");
    }
    app(buf, n, &k, "</Pixels>");
    for (size_t r = 0; r < nrois; r++)
        app(buf, n, &k, "<ROIRef ID=\"ROI:%u\"/>", s->rois[r].id);
    app(buf, n, &k, "</Image>");
    if (nrois) {
        app(buf, n, &k, "<StructuredAnnotations>");
        for (size_t r = 0; r < nrois; r++)
            app(buf, n, &k, "%s", s->rois[r].ann);
        app(buf, n, &k, "</StructuredAnnotations>");
    }
    for (size_t r = 0; r < nrois; r++)
        app(buf, n, &k, "%s", s->rois[r].xml);
    app(buf, n, &k, "</OME>");
    return k;
}

static void side_line(struct store *s, const char *line)
{
    if (s->side && fputs(line, s->side) < 0)
        s->failed = 1;
}

static int tiff_open(struct store **out, const char *path, const struct store_info *info,
                     char *err, size_t n)
{
    struct store *s = calloc(1, sizeof *s);
    if (!s) {
        snprintf(err, n, "out of memory");
        return -1;
    }
    snprintf(s->path, sizeof s->path, "%s", path);
    s->info = *info;
    const char *base = strrchr(path, '/');
    snprintf(s->name, sizeof s->name, "%s", base ? base + 1 : path);
    for (char *c = s->name; *c; c++) /* it goes into XML as it is */
        if (*c == '<' || *c == '>' || *c == '&' || *c == '"' || (unsigned char)*c < 0x20 ||
            (unsigned char)*c >= 0x80)
            *c = '_';
    /* run.ome.tif -> run.events.jsonl */
    snprintf(s->sidecar, sizeof s->sidecar, "%s", path);
    char *dot = strstr(s->sidecar, ".ome.tif");
    if (!dot)
        dot = strrchr(s->sidecar, '.');
    if (dot)
        *dot = 0;
    strncat(s->sidecar, ".events.jsonl", sizeof s->sidecar - strlen(s->sidecar) - 1);
    time_t now = time(NULL);
    struct tm tm;
    gmtime_r(&now, &tm);
    strftime(s->created, sizeof s->created, "%Y-%m-%dT%H:%M:%S", &tm);
    size_t planes = info->frames_expected > 0 ? (size_t)info->frames_expected : 0;
    if (planes > 40000) /* 8 MB of description at most; the sidecar has every frame anyway */
        planes = 0;
    s->reserved = 4096 + planes * PLANE_BYTES + ROI_BYTES;
    int fd = open(path, O_WRONLY | O_CREAT | O_EXCL, 0644);
    if (fd < 0) {
        snprintf(err, n, "%s: cannot create: %s", path, strerror(errno));
        free(s);
        return -1;
    }
    close(fd);
    int sfd = open(s->sidecar, O_WRONLY | O_CREAT | O_EXCL, 0644);
    if (sfd < 0 || !(s->side = fdopen(sfd, "w"))) {
        snprintf(err, n, "%s: cannot create: %s", s->sidecar, strerror(errno));
        if (sfd >= 0)
            close(sfd);
        unlink(path);
        free(s);
        return -1;
    }
    TIFFSetWarningHandler(NULL);
    TIFFSetErrorHandler(NULL);
    s->tif = TIFFOpen(path, "w8");
    if (!s->tif) {
        snprintf(err, n, "%s: cannot open as BigTIFF", path);
        fclose(s->side);
        free(s);
        return -1;
    }
    char head[1024];
    snprintf(head, sizeof head,
             "{\"type\": \"run\", \"format\": \"ome-tiff\", \"fesla_version\": \"%s\", \"width\": %d, "
             "\"height\": %d, \"pixel_um\": %.9g, \"exposure_s\": %.9g, \"interval_s\": %.9g, "
             "\"em_gain\": %.9g, \"binning\": %d, \"roi\": [%d, %d, %d, %d], "
             "\"trace_columns\": [\"t_s\", \"x_um\", \"y_um\", \"z_um\", \"gate\", \"shutter\"]",
             info->fesla_version ? info->fesla_version : "", info->width, info->height,
             info->pixel_um, info->exposure_s, info->interval_s, info->em_gain, info->binning,
             info->roi[0], info->roi[1], info->roi[2], info->roi[3]);
    side_line(s, head);
    side_line(s, ", \"config\": ");
    side_line(s, info->config_json ? info->config_json : "null");
    side_line(s, ", \"calibration\": ");
    side_line(s, info->calibration_json ? info->calibration_json : "null");
    side_line(s, "}\n");
    fflush(s->side);
    *out = s;
    return 0;
}

static int tiff_frame(struct store *s, const struct store_frame *f, char *err, size_t n)
{
    if (s->failed)
        return -1;
    TIFF *t = s->tif;
    const struct store_info *i = &s->info;
    TIFFSetField(t, TIFFTAG_IMAGEWIDTH, (uint32_t)i->width);
    TIFFSetField(t, TIFFTAG_IMAGELENGTH, (uint32_t)i->height);
    TIFFSetField(t, TIFFTAG_BITSPERSAMPLE, 16);
    TIFFSetField(t, TIFFTAG_SAMPLESPERPIXEL, 1);
    TIFFSetField(t, TIFFTAG_SAMPLEFORMAT, SAMPLEFORMAT_UINT);
    TIFFSetField(t, TIFFTAG_PHOTOMETRIC, PHOTOMETRIC_MINISBLACK);
    TIFFSetField(t, TIFFTAG_PLANARCONFIG, PLANARCONFIG_CONTIG);
    TIFFSetField(t, TIFFTAG_COMPRESSION, i->deflate ? COMPRESSION_ADOBE_DEFLATE : COMPRESSION_NONE);
    if (i->deflate)
        TIFFSetField(t, TIFFTAG_ZIPQUALITY, i->deflate);
    TIFFSetField(t, TIFFTAG_ROWSPERSTRIP, (uint32_t)i->height);
    TIFFSetField(t, TIFFTAG_SOFTWARE, "fesla");
    if (s->nplanes == 0) {
        char *desc = malloc(s->reserved);
        if (!desc)
            return fail(s, err, n, "out of memory");
        size_t k = ome_xml(s, desc, s->reserved, i->frames_expected > 0 ? (size_t)i->frames_expected : 1, 0, 0);
        memset(desc + k, ' ', s->reserved - 1 - k); /* the room the final XML will use */
        desc[s->reserved - 1] = 0;
        TIFFSetField(t, TIFFTAG_IMAGEDESCRIPTION, desc);
        free(desc);
        s->t0 = f->t_camera_s;
    }
    errno = 0;
    tmsize_t bytes = (tmsize_t)i->width * i->height * 2;
    if (TIFFWriteEncodedStrip(t, 0, (void *)f->pixels, bytes) < 0 || !TIFFWriteDirectory(t))
        return fail(s, err, n, "writing a page");
    if (s->nplanes == s->cap) {
        size_t cap = s->cap ? 2 * s->cap : 1024;
        struct plane *p = realloc(s->planes, cap * sizeof *p);
        if (!p)
            return fail(s, err, n, "out of memory");
        s->planes = p, s->cap = cap;
    }
    s->planes[s->nplanes++] = (struct plane){f->t_camera_s - s->t0, i->exposure_s, f->stage_um[0],
                                             f->stage_um[1], f->stage_um[2]};
    char line[512];
    snprintf(line, sizeof line,
             "{\"type\": \"frame\", \"index\": %llu, \"page\": %zu, \"t_camera_s\": %.9f, "
             "\"t_host_ns\": %lld, \"stage_x_um\": %.6f, \"stage_y_um\": %.6f, \"stage_z_um\": "
             "%.6f, \"flags\": %u}\n",
             (unsigned long long)f->index, s->nplanes - 1, f->t_camera_s, (long long)f->t_host_ns,
             f->stage_um[0], f->stage_um[1], f->stage_um[2], f->flags);
    side_line(s, line);
    return s->failed ? fail(s, err, n, "writing the sidecar") : 0;
}

/* JSON string literal of text (text is UTF-8 JSON or plain text). */
static void side_string(struct store *s, const char *text)
{
    side_line(s, "\"");
    for (const char *p = text ? text : ""; *p; p++) {
        char e[8];
        if (*p == '"' || *p == '\\')
            snprintf(e, sizeof e, "\\%c", *p);
        else if ((unsigned char)*p < 0x20)
            snprintf(e, sizeof e, "\\u%04x", (unsigned char)*p);
        else
            e[0] = *p, e[1] = 0;
        side_line(s, e);
    }
    side_line(s, "\"");
}

/* text made safe inside an XML attribute or element */
static void app_xml(char *buf, size_t n, size_t *k, const char *text)
{
    for (const char *p = text ? text : ""; *p; p++) {
        if (*p == '<')
            app(buf, n, k, "&lt;");
        else if (*p == '>')
            app(buf, n, k, "&gt;");
        else if (*p == '&')
            app(buf, n, k, "&amp;");
        else if (*p == '"')
            app(buf, n, k, "&quot;");
        else if ((unsigned char)*p >= 0x20)
            app(buf, n, k, "%c", *p);
    }
}

/* The cut's ROI (one Polyline per beam-on run, in this file's pixels) and its annotation;
 * called twice, to size and to fill. */
static size_t roi_xml(const struct store *s, const struct store_cut *c, char *buf, size_t n)
{
    const struct store_info *i = &s->info;
    size_t k = 0;
    int shape = 0;
    app(buf, n, &k, "<ROI ID=\"ROI:%u\" Name=\"cut %u\"><Union>", c->id, c->id);
    for (size_t a = 0; a < c->noutline;) {
        size_t b = a;
        while (b < c->noutline && !isnan(c->outline[b][0]))
            b++;
        if (b > a) {
            app(buf, n, &k, b - a > 1 ? "<Polyline ID=\"Shape:%u:%d\" Points=\"" : "<Point ID=\"Shape:%u:%d\" ",
                c->id, shape++);
            for (size_t p = a; p < b; p++) {
                double x = (c->outline[p][0] - i->roi[0]) / i->binning, y = (c->outline[p][1] - i->roi[1]) / i->binning;
                if (b - a > 1)
                    app(buf, n, &k, "%s%.2f,%.2f", p > a ? " " : "", x, y);
                else
                    app(buf, n, &k, "X=\"%.2f\" Y=\"%.2f\"", x, y);
            }
            app(buf, n, &k, "%sStrokeColor=\"-16776961\" Text=\"cut %u %s\"/>", b - a > 1 ? "\" " : " ", c->id, c->status);
        }
        a = b + 1;
    }
    if (!shape) /* no pulse delivered: the ROI still says the cut was there */
        app(buf, n, &k, "<Label ID=\"Shape:%u:0\" X=\"0\" Y=\"0\" Text=\"cut %u %s: no pulse\"/>", c->id, c->id, c->status);
    app(buf, n, &k, "</Union><AnnotationRef ID=\"Annotation:Cut:%u\"/></ROI>", c->id);
    return k;
}

static size_t ann_xml(const struct store_cut *c, char *buf, size_t n)
{
    size_t k = 0;
    app(buf, n, &k,
        "<MapAnnotation ID=\"Annotation:Cut:%u\" Namespace=\"fesla.cut\"><Description>fesla cut %u: the "
        "shapes are where its delivered pulses appear in the image</Description><Value>"
        "<M K=\"cut_id\">%u</M><M K=\"status\">%s</M><M K=\"pulses\">%llu</M>"
        "<M K=\"err_p99_um\">%.6g</M><M K=\"coverage\">%.6g</M><M K=\"frame_first\">%lld</M>"
        "<M K=\"frame_last\">%lld</M><M K=\"t_start_ns\">%lld</M><M K=\"t_end_ns\">%lld</M>"
        "<M K=\"reason\">",
        c->id, c->id, c->id, c->status, (unsigned long long)c->pulses, c->err_p99_um, c->coverage,
        (long long)c->frame_first, (long long)c->frame_last, (long long)c->t_start_ns, (long long)c->t_end_ns);
    app_xml(buf, n, &k, c->reason);
    app(buf, n, &k, "</M><M K=\"pattern\">");
    app_xml(buf, n, &k, c->pattern_json);
    app(buf, n, &k, "</M></Value></MapAnnotation>");
    return k;
}

static void keep_roi(struct store *s, const struct store_cut *c)
{
    struct roi *r = realloc(s->rois, (s->nrois + 1) * sizeof *r);
    if (!r)
        return;
    s->rois = r;
    size_t nx = roi_xml(s, c, NULL, 0) + 1, na = ann_xml(c, NULL, 0) + 1;
    char *x = malloc(nx), *a = malloc(na);
    if (!x || !a) {
        free(x), free(a);
        return;
    }
    roi_xml(s, c, x, nx);
    ann_xml(c, a, na);
    s->rois[s->nrois++] = (struct roi){x, a, c->id};
}

static int tiff_cut(struct store *s, const struct store_cut *c, char *err, size_t n)
{
    if (s->failed)
        return -1;
    if (c->running)
        return 0; /* a line cannot be updated: the sidecar gets the cut, whole, when it ends */
    keep_roi(s, c);
    char line[1024];
    snprintf(line, sizeof line,
             "{\"type\": \"cut\", \"id\": %u, \"t_start_ns\": %lld, \"t_end_ns\": %lld, "
             "\"frame_first\": %lld, \"frame_last\": %lld, \"status\": \"%s\", \"pulses\": %llu, "
             "\"pulses_counted\": %lld, "
             "\"err_p99_um\": %.6g, \"err_max_um\": %.6g, \"coverage\": %.6g, \"reason\": ",
             c->id, (long long)c->t_start_ns, (long long)c->t_end_ns, (long long)c->frame_first,
             (long long)c->frame_last, c->status, (unsigned long long)c->pulses,
             (long long)c->pulses_counted, c->err_p99_um,
             c->err_max_um, c->coverage);
    side_line(s, line);
    side_string(s, c->reason);
    side_line(s, ", \"pattern\": ");
    side_line(s, c->pattern_json && *c->pattern_json ? c->pattern_json : "null");
    snprintf(line, sizeof line, ", \"model_rms_um\": %.6g, \"model_max_um\": %.6g, \"model_drift\": %d, "
             "\"model_check\": ", isfinite(c->model_rms_um) ? c->model_rms_um : -1,
             isfinite(c->model_max_um) ? c->model_max_um : -1, c->model_drift);
    side_line(s, line);
    side_line(s, c->model_check_json ? c->model_check_json : "null");
    side_line(s, "}\n");
    snprintf(line, sizeof line, "{\"type\": \"trace\", \"cut_id\": %u, \"data\": [", c->id);
    side_line(s, line);
    for (size_t i = 0; i < c->ntrace; i++) {
        const double *r = c->trace[i];
        snprintf(line, sizeof line, "%s[%.6f, %.6f, %.6f, %.6f, %d, %d]", i ? ", " : "", r[0],
                 r[1], r[2], r[3], (int)r[4], (int)r[5]);
        side_line(s, line);
    }
    side_line(s, "]}\n");
    return s->failed ? fail(s, err, n, "writing the sidecar") : 0;
}

static int tiff_event(struct store *s, int64_t t_ns, const char *topic, const char *json,
                      char *err, size_t n)
{
    if (s->failed)
        return -1;
    char line[128];
    snprintf(line, sizeof line, "{\"type\": \"event\", \"t_ns\": %lld, \"topic\": \"%s\", \"json\": ",
             (long long)t_ns, topic);
    side_line(s, line);
    side_string(s, json);
    side_line(s, "}\n");
    return s->failed ? fail(s, err, n, "writing the sidecar") : 0;
}

/* JSON has no NaN: a number that is not finite is null. */
static void side_number(char *buf, size_t n, const char *key, double v)
{
    if (isfinite(v))
        snprintf(buf, n, ", \"%s\": %.9g", key, v);
    else
        snprintf(buf, n, ", \"%s\": null", key);
}

static int tiff_track(struct store *s, const struct store_track *rows, size_t k, char *err, size_t n)
{
    if (s->failed)
        return -1;
    for (size_t i = 0; i < k; i++) {
        const struct store_track *r = &rows[i];
        char line[200], num[64];
        snprintf(line, sizeof line, "{\"type\": \"track\", \"frame\": %llu, \"t_ns\": %lld, "
                 "\"target\": \"%s\", \"found\": %s, \"moving\": %s", (unsigned long long)r->frame,
                 (long long)r->t_ns, r->target ? "anterior" : "posterior", r->found ? "true" : "false",
                 r->moving ? "true" : "false");
        side_line(s, line);
        const char *keys[] = {"t_s", "x_um", "y_um", "z_um", "u_px", "v_px", "vx_um_s", "vy_um_s",
                              "signal", "sigma_um", "amplitude_um", "period_s", "phase_deg"};
        double vals[] = {r->t_s, r->x_um, r->y_um, r->z_um, r->u_px, r->v_px, r->vx_um_s,
                         r->vy_um_s, r->signal, r->sigma_um, r->amplitude_um, r->period_s,
                         r->phase_deg};
        for (size_t j = 0; j < sizeof vals / sizeof *vals; j++) {
            side_number(num, sizeof num, keys[j], vals[j]);
            side_line(s, num);
        }
        side_line(s, "}\n");
    }
    return s->failed ? fail(s, err, n, "writing the sidecar") : 0;
}

static int tiff_flush(struct store *s, char *err, size_t n)
{
    if (s->failed)
        return -1;
    errno = 0;
    if (fflush(s->side) || !TIFFFlush(s->tif))
        return fail(s, err, n, "flushing");
    return 0;
}

/* Overwrite the first page's ImageDescription (tag 270) in place with the final XML. */
static int rewrite_description(struct store *s)
{
    /* the planes first, then as many cuts as fit; else the sidecar alone has them */
    int planes = ome_xml(s, NULL, 0, s->nplanes, 1, 0) + 1 <= s->reserved;
    size_t nrois = s->nrois;
    while (nrois && ome_xml(s, NULL, 0, s->nplanes, planes, nrois) + 1 > s->reserved)
        nrois--;
    char *xml = malloc(s->reserved);
    if (!xml)
        return -1;
    size_t k = ome_xml(s, xml, s->reserved, s->nplanes, planes, nrois);
    memset(xml + k, ' ', s->reserved - 1 - k);
    xml[s->reserved - 1] = 0;
    int fd = open(s->path, O_RDWR);
    int rc = -1;
    unsigned char hdr[16], cnt[8], ent[20];
    if (fd >= 0 && pread(fd, hdr, 16, 0) == 16 && hdr[0] == 'I' && hdr[2] == 43) {
        uint64_t ifd;
        memcpy(&ifd, hdr + 8, 8); /* little-endian host and file: libtiff writes native order */
        uint64_t nent;
        if (pread(fd, cnt, 8, (off_t)ifd) == 8) {
            memcpy(&nent, cnt, 8);
            for (uint64_t e = 0; e < nent && e < 1000; e++) {
                if (pread(fd, ent, 20, (off_t)(ifd + 8 + e * 20)) != 20)
                    break;
                uint16_t tag;
                uint64_t count, off;
                memcpy(&tag, ent, 2);
                memcpy(&count, ent + 4, 8);
                memcpy(&off, ent + 12, 8);
                if (tag == 270 && count == s->reserved) {
                    rc = pwrite(fd, xml, s->reserved, (off_t)off) == (ssize_t)s->reserved ? 0 : -1;
                    break;
                }
            }
        }
    }
    if (fd >= 0 && (fsync(fd) || close(fd)))
        rc = -1;
    free(xml);
    return rc;
}

static int tiff_close(struct store *s, int64_t *bytes, char *err, size_t n)
{
    int rc = 0;
    if (s->tif)
        TIFFClose(s->tif);
    if (s->side && fclose(s->side) && !rc)
        rc = fail(s, err, n, "closing the sidecar");
    if (s->nplanes && rewrite_description(s) && !rc)
        rc = fail(s, err, n, "writing the final OME-XML");
    struct stat st;
    *bytes = stat(s->path, &st) == 0 ? (int64_t)st.st_size : 0;
    for (size_t r = 0; r < s->nrois; r++)
        free(s->rois[r].xml), free(s->rois[r].ann);
    free(s->rois);
    free(s->planes);
    free(s);
    return rc;
}

const struct store_ops store_tiff = {"ome-tiff", ".ome.tif", tiff_open, tiff_frame, tiff_cut,
                                     tiff_event, tiff_track, tiff_flush, tiff_close};
