/* The drive link's SocketCAN socket: see pendulum/can_socket.h. */
#include "pendulum/can_socket.h"

#include <errno.h>
#include <linux/can.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <stdio.h>
#include <string.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <unistd.h>

void cansock_init(struct can_socket *s)
{
    memset(s, 0, sizeof *s);
    s->fd = -1;
}

static int gone(int err)
{
    return err == ENETDOWN || err == ENODEV || err == ENXIO;
}

int cansock_open(struct can_socket *s, const char *ifname, const struct cansock_filter *filters,
                 int nfilters, int err_frames, char *msg, size_t msglen)
{
    int err = CANSOCK_FAILED;
    cansock_close(s);
    snprintf(s->ifname, sizeof s->ifname, "%s", ifname);
    int fd = socket(PF_CAN, SOCK_RAW | SOCK_NONBLOCK | SOCK_CLOEXEC, CAN_RAW);
    if (fd < 0) {
        snprintf(msg, msglen, "no SocketCAN here: %s", strerror(errno));
        return CANSOCK_NO_CAN;
    }
    const unsigned idx = if_nametoindex(ifname);
    if (!idx) {
        snprintf(msg, msglen, "%s: no such interface", ifname);
        err = CANSOCK_ABSENT;
        goto fail;
    }
    if (filters) {
        struct can_filter f[CANSOCK_FILTERS_MAX];
        if (nfilters < 0 || nfilters > CANSOCK_FILTERS_MAX) {
            snprintf(msg, msglen, "%d receive filters (at most %d)", nfilters, CANSOCK_FILTERS_MAX);
            goto fail;
        }
        for (int i = 0; i < nfilters; i++) {
            /* An exact standard identifier of a data frame: extended and remote frames fail
             * the mask. */
            const uint32_t mask = filters[i].mask ? filters[i].mask & CAN_SFF_MASK : CAN_SFF_MASK;
            f[i].can_id = filters[i].id & mask;
            f[i].can_mask = mask | CAN_EFF_FLAG | CAN_RTR_FLAG;
        }
        if (setsockopt(fd, SOL_CAN_RAW, CAN_RAW_FILTER, f, (socklen_t)(nfilters * sizeof f[0])) != 0) {
            snprintf(msg, msglen, "%s: receive filter: %s", ifname, strerror(errno));
            goto fail;
        }
    }
    if (err_frames) {
        can_err_mask_t mask = CAN_ERR_MASK;
        if (setsockopt(fd, SOL_CAN_RAW, CAN_RAW_ERR_FILTER, &mask, sizeof mask) != 0) {
            snprintf(msg, msglen, "%s: error frames: %s", ifname, strerror(errno));
            goto fail;
        }
    }
    struct sockaddr_can addr = {.can_family = AF_CAN, .can_ifindex = (int)idx};
    if (bind(fd, (struct sockaddr *)&addr, sizeof addr) != 0) {
        snprintf(msg, msglen, "%s: %s", ifname, strerror(errno));
        goto fail;
    }
    s->fd = fd;
    return 0;
fail:
    close(fd);
    return err;
}

int cansock_link_up(const struct can_socket *s)
{
    if (s->fd < 0 || if_nametoindex(s->ifname) == 0) {
        return 0;
    }
    struct ifreq ifr;
    memset(&ifr, 0, sizeof ifr);
    snprintf(ifr.ifr_name, sizeof ifr.ifr_name, "%s", s->ifname);
    return ioctl(s->fd, SIOCGIFFLAGS, &ifr) == 0 && (ifr.ifr_flags & IFF_UP);
}

enum cansock_rx cansock_read(struct can_socket *s, struct co_frame *f, uint32_t *err_class,
                             uint8_t err_data[8])
{
    if (s->fd < 0) {
        return CANSOCK_NONE;
    }
    struct can_frame cf;
    const ssize_t n = read(s->fd, &cf, sizeof cf);
    if (n < 0) {
        return gone(errno) ? CANSOCK_GONE : CANSOCK_NONE;
    }
    s->rx++;
    if (n != (ssize_t)sizeof cf || cf.len > 8) {
        s->rx_bad++;
        return CANSOCK_BAD;
    }
    if (cf.can_id & CAN_ERR_FLAG) {
        *err_class = cf.can_id & CAN_ERR_MASK;
        memcpy(err_data, cf.data, 8);
        return CANSOCK_ERROR;
    }
    if (cf.can_id & (CAN_EFF_FLAG | CAN_RTR_FLAG)) {
        s->rx_bad++;
        return CANSOCK_BAD;
    }
    f->id = cf.can_id & CAN_SFF_MASK;
    f->len = cf.len;
    memset(f->data, 0, sizeof f->data);
    memcpy(f->data, cf.data, cf.len);
    return CANSOCK_FRAME;
}

int cansock_write(struct can_socket *s, const struct co_frame *f)
{
    if (s->fd < 0) {
        s->tx_dropped++;
        return -1;
    }
    struct can_frame cf;
    memset(&cf, 0, sizeof cf);
    cf.can_id = f->id;
    cf.len = f->len;
    memcpy(cf.data, f->data, f->len);
    if (write(s->fd, &cf, sizeof cf) == (ssize_t)sizeof cf) {
        s->tx++;
        return 0;
    }
    s->tx_dropped++;
    return gone(errno) ? -2 : -1;
}

void cansock_close(struct can_socket *s)
{
    if (s->fd >= 0) {
        close(s->fd);
    }
    s->fd = -1;
}
