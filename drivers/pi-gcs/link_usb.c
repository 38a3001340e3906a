/* link_usb.c — a PI controller on USB: vendor 0x1a72, raw bulk endpoints, commands padded with
 * NULs to an even length, trailing NULs stripped from replies. A libusb hotplug callback turns
 * an unplugged controller into FESLA_E_LOST at the next call (and the daemon makes the beam
 * safe); without hotplug support the next transfer's error says the same. */
#include "link.h"

#include "fesla-driver-util.h"

#include <libusb.h>
#include <pthread.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define PI_VENDOR 0x1a72

struct usb_link {
    struct gcs_link base;
    libusb_context *ctx;
    libusb_device_handle *h;
    libusb_hotplug_callback_handle hp;
    int has_hp;
    unsigned char ep_in, ep_out;
    atomic_int lost, stop;
    pthread_t events;
    unsigned char pending[1024]; /* a bulk packet larger than what the caller took */
    size_t npending, opending;
};

static int on_hotplug(libusb_context *ctx, libusb_device *dev, libusb_hotplug_event ev, void *data)
{
    (void)ctx, (void)ev;
    struct usb_link *u = data;
    if (u->h && libusb_get_device(u->h) == dev)
        atomic_store(&u->lost, 1);
    return 0;
}

static void *event_thread(void *arg)
{
    struct usb_link *u = arg;
    while (!atomic_load(&u->stop)) {
        struct timeval tv = {0, 100000};
        libusb_handle_events_timeout_completed(u->ctx, &tv, NULL);
    }
    return NULL;
}

static int usb_status(int rc)
{
    return rc == LIBUSB_ERROR_NO_DEVICE || rc == LIBUSB_ERROR_PIPE ? FESLA_E_LOST
           : rc == LIBUSB_ERROR_TIMEOUT                           ? FESLA_E_TIMEOUT
                                                                  : FESLA_E_IO;
}

static int usb_write(struct gcs_link *l, const void *buf, size_t n, int timeout_ms, struct fesla_derr *e)
{
    struct usb_link *u = (struct usb_link *)l;
    if (atomic_load(&u->lost))
        return fesla_fail(e, FESLA_E_LOST, "%s: unplugged", l->desc);
    unsigned char tmp[4096];
    size_t len = n + (n & 1);
    if (len > sizeof tmp)
        return fesla_fail(e, FESLA_E_INVALID, "%s: command of %zu bytes too long", l->desc, n);
    memcpy(tmp, buf, n);
    if (len > n)
        tmp[n] = 0;
    int done = 0;
    int rc = libusb_bulk_transfer(u->h, u->ep_out, tmp, (int)len, &done, (unsigned)timeout_ms);
    if (rc)
        return fesla_fail(e, usb_status(rc), "%s: write: %s", l->desc, libusb_strerror(rc));
    return 0;
}

static int usb_read(struct gcs_link *l, void *buf, size_t max, int timeout_ms, struct fesla_derr *e)
{
    struct usb_link *u = (struct usb_link *)l;
    if (atomic_load(&u->lost))
        return fesla_fail(e, FESLA_E_LOST, "%s: unplugged", l->desc), -1;
    if (u->npending == u->opending) {
        int got = 0;
        int rc = libusb_bulk_transfer(u->h, u->ep_in, u->pending, sizeof u->pending, &got,
                                      (unsigned)timeout_ms);
        if (rc == LIBUSB_ERROR_TIMEOUT && got == 0)
            return 0;
        if (rc && rc != LIBUSB_ERROR_TIMEOUT)
            return fesla_fail(e, usb_status(rc), "%s: read: %s", l->desc, libusb_strerror(rc)), -1;
        while (got > 0 && u->pending[got - 1] == 0) /* the padding */
            got--;
        u->npending = (size_t)got, u->opending = 0;
        if (!got)
            return 0;
    }
    size_t k = u->npending - u->opending < max ? u->npending - u->opending : max;
    memcpy(buf, u->pending + u->opending, k);
    u->opending += k;
    return (int)k;
}

static void usb_close(struct gcs_link *l)
{
    struct usb_link *u = (struct usb_link *)l;
    atomic_store(&u->stop, 1);
    if (u->has_hp) {
        libusb_hotplug_deregister_callback(u->ctx, u->hp);
        pthread_join(u->events, NULL);
    }
    if (u->h) {
        libusb_release_interface(u->h, 0);
        libusb_close(u->h);
    }
    libusb_exit(u->ctx);
    free(u);
}

static const struct gcs_link_ops usb_ops = {usb_write, usb_read, usb_close};

struct gcs_link *gcs_usb_open(const char *serial, struct fesla_derr *e)
{
    struct usb_link *u = calloc(1, sizeof *u);
    if (!u)
        return fesla_fail(e, FESLA_E_NOMEM, "usb: out of memory"), NULL;
    u->base.ops = &usb_ops;
    snprintf(u->base.desc, sizeof u->base.desc, "usb %04x:* %s", PI_VENDOR, serial && *serial ? serial : "(first)");
    if (libusb_init(&u->ctx)) {
        fesla_fail(e, FESLA_E_IO, "%s: libusb_init failed", u->base.desc);
        free(u);
        return NULL;
    }
    libusb_device **list;
    ssize_t n = libusb_get_device_list(u->ctx, &list);
    for (ssize_t i = 0; i < n && !u->h; i++) {
        struct libusb_device_descriptor dd;
        if (libusb_get_device_descriptor(list[i], &dd) || dd.idVendor != PI_VENDOR)
            continue;
        libusb_device_handle *h;
        if (libusb_open(list[i], &h))
            continue;
        char sn[128] = "";
        if (dd.iSerialNumber)
            libusb_get_string_descriptor_ascii(h, dd.iSerialNumber, (unsigned char *)sn, sizeof sn);
        if (serial && *serial && strcmp(sn, serial)) {
            libusb_close(h);
            continue;
        }
        struct libusb_config_descriptor *cd;
        u->ep_in = u->ep_out = 0; /* this candidate's own endpoints, not the last one's */
        if (libusb_get_active_config_descriptor(list[i], &cd) == 0) {
            const struct libusb_interface_descriptor *id = &cd->interface[0].altsetting[0];
            for (int k = 0; k < id->bNumEndpoints; k++) {
                const struct libusb_endpoint_descriptor *ep = &id->endpoint[k];
                if ((ep->bmAttributes & 3) != LIBUSB_TRANSFER_TYPE_BULK)
                    continue;
                if (ep->bEndpointAddress & LIBUSB_ENDPOINT_IN)
                    u->ep_in = ep->bEndpointAddress;
                else
                    u->ep_out = ep->bEndpointAddress;
            }
            libusb_free_config_descriptor(cd);
        }
        libusb_set_auto_detach_kernel_driver(h, 1);
        if (!u->ep_in || !u->ep_out || libusb_claim_interface(h, 0)) {
            libusb_close(h);
            continue;
        }
        u->h = h;
        snprintf(u->base.desc, sizeof u->base.desc, "usb %04x:%04x %s", dd.idVendor, dd.idProduct, sn);
    }
    libusb_free_device_list(list, 1);
    if (!u->h) {
        fesla_fail(e, FESLA_E_LOST, "%s: no PI controller on USB (vendor 0x%04x)%s", u->base.desc,
                   PI_VENDOR, serial && *serial ? " with that serial number" : "");
        libusb_exit(u->ctx);
        free(u);
        return NULL;
    }
    if (libusb_has_capability(LIBUSB_CAP_HAS_HOTPLUG) &&
        libusb_hotplug_register_callback(u->ctx, LIBUSB_HOTPLUG_EVENT_DEVICE_LEFT, 0, PI_VENDOR,
                                         LIBUSB_HOTPLUG_MATCH_ANY, LIBUSB_HOTPLUG_MATCH_ANY,
                                         on_hotplug, u, &u->hp) == LIBUSB_SUCCESS) {
        u->has_hp = 1;
        pthread_create(&u->events, NULL, event_thread, u);
    }
    return &u->base;
}
