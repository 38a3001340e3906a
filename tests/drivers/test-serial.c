/* test-serial — drivers/serial.c: how a port is named, found and opened.
 *
 * No test machine has a USB-serial adapter, so the USB paths are checked where they can fail
 * without one: a malformed identity is refused by name, an identity no port has is "lost" (the
 * daemon's word for "not there", which it retries), and every listed port has the documented
 * columns. A pseudo-terminal goes through the termios path (libserialport refuses ptys) and
 * must come out raw, non-blocking, at the baud asked for, and carry bytes both ways.
 */
#include "serial.h"

#include <errno.h>
#include <fcntl.h>
#include <pty.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <unistd.h>

#include <cmocka.h>

static void malformed_usb_identities_are_refused_by_name(void **state)
{
    (void)state;
    static const char *bad[] = {"usb:", "usb:0403", "usb:0403:", "usb:zz:6001", "usb:0403:6001x",
                                "usb:10000:6001", "usb:-1:6001"};
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        struct fesla_derr e = {0, ""};
        assert_int_equal(fesla_serial_open(bad[i], 115200, "shutter", &e), -1);
        assert_int_equal(e.code, FESLA_E_INVALID);
        assert_non_null(strstr(e.message, "shutter: device:"));
        assert_non_null(strstr(e.message, bad[i]));
    }
}

static void an_identity_no_port_has_is_lost(void **state)
{
    (void)state;
    struct fesla_derr e = {0, ""};
    assert_int_equal(fesla_serial_open("usb:fffe:fffd:NOSUCH", 9600, "stage", &e), -1);
    assert_int_equal(e.code, FESLA_E_LOST);
    assert_non_null(strstr(e.message, "no serial port has USB identity usb:fffe:fffd:NOSUCH"));
    char path[64];
    assert_int_equal(fesla_serial_resolve("/dev/ttyUSB7", path, sizeof path, "x", &e), FESLA_OK);
    assert_string_equal(path, "/dev/ttyUSB7"); /* a path is itself */
}

static void missing_paths_non_ttys_and_odd_bauds(void **state)
{
    (void)state;
    struct fesla_derr e = {0, ""};
    assert_int_equal(fesla_serial_open("/dev/fesla-no-such-port", 9600, "sc10", &e), -1);
    assert_int_equal(e.code, FESLA_E_LOST);
    assert_int_equal(fesla_serial_open("/dev/null", 9600, "sc10", &e), -1);
    assert_int_equal(e.code, FESLA_E_INVALID);
    assert_non_null(strstr(e.message, "not a serial port"));
    assert_int_equal(fesla_serial_open("/dev/null", 12345, "sc10", &e), -1);
    assert_non_null(strstr(e.message, "baud: not a standard rate (got 12345)"));
}

static void a_pty_opens_raw_through_termios(void **state)
{
    (void)state;
    int master, slave;
    char name[128];
    assert_int_equal(openpty(&master, &slave, name, NULL, NULL), 0);
    struct fesla_derr e = {0, ""};
    int fd = fesla_serial_open(name, 57600, "pty", &e);
    assert_true(fd >= 0);
    struct termios t;
    assert_int_equal(tcgetattr(fd, &t), 0);
    assert_int_equal(cfgetospeed(&t), B57600);
    assert_false(t.c_lflag & (ICANON | ECHO));
    assert_false(t.c_iflag & (IXON | ICRNL));
    assert_true(fcntl(fd, F_GETFL) & O_NONBLOCK);
    assert_true(fcntl(fd, F_GETFD) & FD_CLOEXEC);
    /* bytes both ways, untouched: a CR stays a CR */
    assert_int_equal(fesla_fd_write(fd, "HI\r\n", 4, 1000, "pty", &e), FESLA_OK);
    char buf[16];
    ssize_t got = 0;
    for (int i = 0; i < 100 && got < 4; i++) {
        ssize_t r = read(master, buf + got, sizeof buf - got);
        if (r > 0)
            got += r;
        else
            usleep(10000);
    }
    assert_int_equal(got, 4);
    assert_memory_equal(buf, "HI\r\n", 4);
    assert_int_equal(write(master, "OK\r", 3), 3);
    int n = fesla_fd_read(fd, buf, sizeof buf, 1000, "pty", &e);
    assert_int_equal(n, 3);
    assert_memory_equal(buf, "OK\r", 3);
    /* the far end goes away: lost, not a timeout */
    close(master);
    close(slave);
    n = fesla_fd_read(fd, buf, sizeof buf, 1000, "pty", &e);
    assert_int_equal(n, -1);
    assert_int_equal(e.code, FESLA_E_LOST);
    close(fd);
}

static void every_listed_port_has_four_columns(void **state)
{
    (void)state;
    char *text = NULL;
    size_t len = 0;
    FILE *f = open_memstream(&text, &len);
    int n = fesla_serial_list(f);
    fclose(f);
    assert_true(n >= 0);
    int lines = 0;
    for (char *line = strtok(text, "\n"); line; line = strtok(NULL, "\n"), lines++) {
        int tabs = 0;
        for (char *c = line; *c; c++)
            tabs += *c == '\t';
        assert_int_equal(tabs, 3);
        assert_true(!strncmp(line, "/dev/", 5));
        char *usb = strstr(line, "\tusb\t");
        if (usb) /* a USB port names itself the way a config may name it */
            assert_true(!strncmp(usb + 5, "usb:", 4));
    }
    assert_int_equal(lines, n);
    free(text);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(malformed_usb_identities_are_refused_by_name),
        cmocka_unit_test(an_identity_no_port_has_is_lost),
        cmocka_unit_test(missing_paths_non_ttys_and_odd_bauds),
        cmocka_unit_test(a_pty_opens_raw_through_termios),
        cmocka_unit_test(every_listed_port_has_four_columns),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
