/* calibration.c — the three frames and the maps between them. */
#include "calibration.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

void calibration_init(struct calibration *cal, const struct calibration_cfg *cfg,
                      double camera_pixel_um, int sensor_w, int sensor_h)
{
    double sg[3] = {1, 1, 1};
    sscanf(cfg->axis_signs, "%lf , %lf , %lf", &sg[0], &sg[1], &sg[2]);
    memcpy(cal->signs, sg, sizeof sg);
    calibration_set_embryo_angle(cal, cfg->embryo_angle_deg);
    double b = cfg->image_angle_deg * M_PI / 180, cb = cos(b), sb = sin(b);
    double fu = cfg->image_flip & 1 ? -1 : 1, fv = cfg->image_flip & 2 ? -1 : 1;
    cal->M[0] = cb * fu, cal->M[1] = -sb * fv;
    cal->M[2] = sb * fu, cal->M[3] = cb * fv;
    cal->um_per_pixel = cfg->um_per_pixel > 0 ? cfg->um_per_pixel : camera_pixel_um;
    snprintf(cal->source, sizeof cal->source, "config");
    cal->date[0] = 0;
    cal->residual_px = 0;
    cal->focus_px[0] = sensor_w / 2.0;
    cal->focus_px[1] = sensor_h / 2.0;
    if (cfg->focus_pixel[0])
        sscanf(cfg->focus_pixel, "%lf , %lf", &cal->focus_px[0], &cal->focus_px[1]);
}

void calibration_set_embryo_angle(struct calibration *cal, double angle_deg)
{
    double a = angle_deg * M_PI / 180, c = cos(a), s = sin(a);
    double Rz[9] = {c, -s, 0, s, c, 0, 0, 0, 1};
    cal->embryo_angle_deg = angle_deg;
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            cal->R[3 * i + j] = cal->signs[i] * Rz[3 * i + j];
}

void calibration_to_stage(const struct calibration *cal, const double anchor[3],
                          const double p[3], double s[3])
{
    for (int i = 0; i < 3; i++)
        s[i] = anchor[i] - (cal->R[3 * i] * p[0] + cal->R[3 * i + 1] * p[1] + cal->R[3 * i + 2] * p[2]);
}

void calibration_to_sample(const struct calibration *cal, const double anchor[3],
                           const double s[3], double p[3])
{
    double d[3] = {anchor[0] - s[0], anchor[1] - s[1], anchor[2] - s[2]};
    for (int j = 0; j < 3; j++) /* R is orthonormal: its inverse is its transpose */
        p[j] = cal->R[j] * d[0] + cal->R[3 + j] * d[1] + cal->R[6 + j] * d[2];
}

void calibration_pixel_anchor(const struct calibration *cal, const double s_now[3], double u,
                              double v, double anchor[3])
{
    double du = (u - cal->focus_px[0]) * cal->um_per_pixel;
    double dv = (v - cal->focus_px[1]) * cal->um_per_pixel;
    anchor[0] = s_now[0] - (cal->M[0] * du + cal->M[1] * dv);
    anchor[1] = s_now[1] - (cal->M[2] * du + cal->M[3] * dv);
    anchor[2] = s_now[2];
}

json_t *calibration_to_json(const struct calibration *cal)
{
    json_t *R = json_array(), *M = json_array();
    for (int i = 0; i < 9; i++)
        json_array_append_new(R, json_real(cal->R[i]));
    for (int i = 0; i < 4; i++)
        json_array_append_new(M, json_real(cal->M[i]));
    json_t *o = json_pack("{sosososfsssf}", "R", R, "image_to_stage", M, "focus_pixel",
                          json_pack("[ff]", cal->focus_px[0], cal->focus_px[1]), "um_per_pixel",
                          cal->um_per_pixel, "source", cal->source, "embryo_angle_deg",
                          cal->embryo_angle_deg);
    if (cal->date[0])
        json_object_set_new(o, "measured", json_pack("{sssf}", "date", cal->date, "residual_px",
                                                     cal->residual_px));
    return o;
}
