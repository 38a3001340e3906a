/* calibration.h — sample frame, stage frame and camera pixels (DESIGN §2).
 *
 * The stage moves the sample under a fixed focus. A focus position p in the sample frame
 * (origin at the anchor, x anterior->posterior) is reached with stage setpoint
 * s = anchor - R p, R = diag(axis_signs) Rz(embryo_angle). A camera pixel (u, v) shows the
 * sample point that lies ((u, v) - focus_pixel) * um_per_pixel from the focus in image axes;
 * M (image_angle, image_flip) turns image axes into stage axes, so bringing that point under
 * the focus means moving the stage by -M d.
 */
#ifndef FESLAD_CALIBRATION_H
#define FESLAD_CALIBRATION_H

#include "config.h"

#include <jansson.h>

struct calibration {
    double R[9];            /* row-major, orthonormal */
    double signs[3];        /* axis_signs: R = diag(signs) Rz(embryo_angle) */
    double embryo_angle_deg;
    double M[4];            /* image (u, v) -> stage (x, y) directions */
    double um_per_pixel;
    double focus_px[2];
    char source[1200];      /* "config", or the file calibration.run wrote */
    char date[32];          /* of the measurement; "" for the config */
    double residual_px;     /* the measurement's */
};

/* From the config; the camera (if any) supplies the pixel size and the sensor's centre when
 * the config leaves them open. */
void calibration_init(struct calibration *cal, const struct calibration_cfg *cfg,
                      double camera_pixel_um, int sensor_w, int sensor_h);
/* The same calibration for an embryo lying at another angle (a cut's anchor.angle_deg). */
void calibration_set_embryo_angle(struct calibration *cal, double angle_deg);
void calibration_to_stage(const struct calibration *cal, const double anchor[3],
                          const double p[3], double s[3]);
void calibration_to_sample(const struct calibration *cal, const double anchor[3],
                           const double s[3], double p[3]);
/* The anchor (stage setpoint putting the sample point seen at pixel u, v under the focus)
 * with the stage now at s_now. */
void calibration_pixel_anchor(const struct calibration *cal, const double s_now[3], double u,
                              double v, double anchor[3]);
json_t *calibration_to_json(const struct calibration *cal);

#endif
