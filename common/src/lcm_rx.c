#include "pendulum/lcm_rx.h"

#include <arpa/inet.h>
#include <errno.h>
#include <netinet/in.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include "pendulum/lcm_url.h"
#include "pendulum/os.h"

/* LCM's udpm wire format (lcm/udpm_util.h): every field big-endian.
 * Short message: magic "LC02", msg_seqno, channel with its NUL, the message.
 * Fragment: magic "LC03", msg_seqno, msg_size, fragment_offset, fragment_no (16 bits),
 * fragments_in_msg (16 bits); fragment 0 then has the channel with its NUL; then the data. */
#define MAGIC_SHORT 0x4c433032u
#define MAGIC_LONG 0x4c433033u
#define SHORT_HEADER 8
#define LONG_HEADER 20
#define DEFAULT_URL "udpm://239.255.76.67:7667?ttl=0"
#define DEFAULT_RCVBUF (2 * 1024 * 1024)

static uint32_t be32(const uint8_t *p)
{
    return (uint32_t)p[0] << 24 | (uint32_t)p[1] << 16 | (uint32_t)p[2] << 8 | (uint32_t)p[3];
}

static uint16_t be16(const uint8_t *p)
{
    return (uint16_t)((uint16_t)p[0] << 8 | p[1]);
}

const char *lcm_rx_open(struct lcm_rx *rx, const char *url)
{
    memset(rx, 0, sizeof *rx);
    rx->fd = -1;
    if (!url || !url[0]) {
        url = getenv("LCM_DEFAULT_URL");
    }
    if (!url || !url[0]) {
        url = DEFAULT_URL;
    }
    struct lcm_url u;
    const char *why = lcm_url_parse(url, &u);
    if (why) {
        return why;
    }
    if (u.provider != LCM_URL_UDPM) {
        return "only udpm:// URLs can be received (the bounded receive path reads udpm)";
    }
    /* recv_buf_size as liblcm takes it, capped where setsockopt's int would not hold it. */
    const int rcvbuf = u.recv_buf_size < (1L << 30) ? (int)u.recv_buf_size : 0;
    const int fd = socket(AF_INET, SOCK_DGRAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
    if (fd < 0) {
        return "cannot open a UDP socket";
    }
    const int one = 1;
    /* As liblcm's receive socket does: every LCM program on the host binds the same port. */
    if (setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one) < 0 ||
        setsockopt(fd, SOL_SOCKET, SO_REUSEPORT, &one, sizeof one) < 0) {
        close(fd);
        return "cannot set SO_REUSEADDR/SO_REUSEPORT";
    }
    /* A buffer that holds a flood's worth of periods; beyond rmem_max only with CAP_NET_ADMIN. */
    const int want = rcvbuf ? rcvbuf : DEFAULT_RCVBUF;
    if (setsockopt(fd, SOL_SOCKET, SO_RCVBUFFORCE, &want, sizeof want) < 0) {
        (void)setsockopt(fd, SOL_SOCKET, SO_RCVBUF, &want, sizeof want);
    }
    socklen_t sl = sizeof rx->rcvbuf;
    (void)getsockopt(fd, SOL_SOCKET, SO_RCVBUF, &rx->rcvbuf, &sl);
    /* The kernel's drop count and its receive time come with each datagram. */
    (void)setsockopt(fd, SOL_SOCKET, SO_RXQ_OVFL, &one, sizeof one);
    (void)setsockopt(fd, SOL_SOCKET, SO_TIMESTAMPNS, &one, sizeof one);
    struct sockaddr_in a = {.sin_family = AF_INET, .sin_port = htons(u.port),
                            .sin_addr.s_addr = htonl(INADDR_ANY)};
    if (bind(fd, (struct sockaddr *)&a, sizeof a) < 0) {
        close(fd);
        return "cannot bind the LCM port";
    }
    struct ip_mreq mreq = {.imr_multiaddr.s_addr = htonl(u.group),
                          .imr_interface.s_addr = htonl(INADDR_ANY)};
    if (setsockopt(fd, IPPROTO_IP, IP_ADD_MEMBERSHIP, &mreq, sizeof mreq) < 0) {
        close(fd);
        return "cannot join the LCM multicast group (is there a multicast route?)";
    }
    rx->fd = fd;
    return NULL;
}

static int subscribe(struct lcm_rx *rx, const char *channel, enum msg_type type,
                     lcm_rx_handler_t handler, void *user, int checked)
{
    const int max = msg_max_size(type);
    if (rx->nsubs >= LCM_RX_SUBS_MAX || strlen(channel) > LCM_RX_CHANNEL_MAX || max <= 0 ||
        max > LCM_RX_MSG_MAX || !handler) {
        return -1;
    }
    struct lcm_rx_sub *s = &rx->subs[rx->nsubs++];
    memset(s, 0, sizeof *s);
    strcpy(s->channel, channel);
    s->type = type;
    s->max_size = max;
    s->checked = checked;
    s->handler = handler;
    s->user = user;
    /* A fragment after the first has no channel: it is bounded by the largest subscription. */
    rx->largest = max > rx->largest ? max : rx->largest;
    return 0;
}

int lcm_rx_subscribe(struct lcm_rx *rx, const char *channel, enum msg_type type,
                     lcm_rx_handler_t handler, void *user)
{
    return subscribe(rx, channel, type, handler, user, 1);
}

int lcm_rx_subscribe_unchecked(struct lcm_rx *rx, const char *channel, enum msg_type type,
                               lcm_rx_handler_t handler, void *user)
{
    return subscribe(rx, channel, type, handler, user, 0);
}

int lcm_rx_fd(const struct lcm_rx *rx)
{
    return rx->fd;
}

const struct lcm_rx_counters *lcm_rx_counters(const struct lcm_rx *rx)
{
    return &rx->n;
}

int64_t lcm_rx_dropped(const struct lcm_rx *rx, const char *channel)
{
    for (int i = 0; i < rx->nsubs; i++) {
        if (!strcmp(rx->subs[i].channel, channel)) {
            return rx->subs[i].dropped;
        }
    }
    return 0;
}

void lcm_rx_close(struct lcm_rx *rx)
{
    if (rx->fd >= 0) {
        close(rx->fd);
    }
    rx->fd = -1;
}

/* The channel at @p p (at most @p n bytes left): its length, or -1 without a NUL in time. */
static int channel_at(const uint8_t *p, int n)
{
    const int lim = n < LCM_RX_CHANNEL_MAX + 1 ? n : LCM_RX_CHANNEL_MAX + 1;
    const uint8_t *z = memchr(p, 0, (size_t)(lim > 0 ? lim : 0));
    return z ? (int)(z - p) : -1;
}

static int find_sub(const struct lcm_rx *rx, const uint8_t *channel)
{
    for (int i = 0; i < rx->nsubs; i++) {
        if (!strcmp(rx->subs[i].channel, (const char *)channel)) {
            return i;
        }
    }
    return -1;
}

static int deliver(struct lcm_rx *rx, int sub, const uint8_t *data, int len, int64_t utime)
{
    struct lcm_rx_sub *s = &rx->subs[sub];
    if (s->checked && !msg_check(s->type, data, len)) {
        rx->n.malformed++;
        s->dropped++;
        return 0;
    }
    lcm_recv_buf_t rb = {.data = (void *)data, .data_size = (uint32_t)len, .recv_utime = utime,
                         .lcm = NULL};
    rx->n.delivered++;
    s->handler(&rb, s->channel, s->user);
    return 1;
}

static int oversized(struct lcm_rx *rx, int sub)
{
    rx->n.oversized++;
    rx->subs[sub].dropped++;
    return 0;
}

static struct lcm_rx_frag *frag_slot(struct lcm_rx *rx, uint32_t addr, uint16_t port,
                                     uint32_t seqno, uint32_t size, uint16_t count)
{
    struct lcm_rx_frag *oldest = NULL;
    for (int i = 0; i < LCM_RX_FRAG_SLOTS; i++) {
        struct lcm_rx_frag *f = &rx->frag[i];
        if (f->used && f->from_addr == addr && f->from_port == port && f->seqno == seqno) {
            if (f->size == size && f->count == count) {
                return f;
            }
            f->used = 0; /* the same number for another message: the old one is lost */
            rx->n.reassemblies_lost++;
        }
        if (!f->used) {
            if (!oldest || oldest->used) {
                oldest = f;
            }
        } else if (!oldest || (oldest->used && f->age < oldest->age)) {
            oldest = f;
        }
    }
    if (oldest->used) {
        rx->n.reassemblies_lost++;
    }
    oldest->used = 1;
    oldest->from_addr = addr;
    oldest->from_port = port;
    oldest->seqno = seqno;
    oldest->size = size;
    oldest->count = count;
    oldest->have = 0;
    oldest->sub = -1;
    oldest->age = ++rx->frag_clock;
    return oldest;
}

/* Every LCM sender cuts a message into consecutive pieces in fragment order. Fragments that
 * each fit but leave a gap or overlap would make a message of bytes no one sent together (the
 * gap holding an older message's). */
static int tiled(const struct lcm_rx_frag *f)
{
    uint32_t at = 0;
    for (int k = 0; k < f->count; k++) {
        if (f->from[k] != at) {
            return 0;
        }
        at = f->to[k];
    }
    return at == f->size;
}

/* One fragment's header, and where its data starts once fragment 0's channel is skipped. */
struct frag_head {
    uint32_t seqno, size, offset;
    uint16_t no, count;
    const uint8_t *data;
    int dlen;
    int sub;                  /* fragment 0: its subscription; else -1 */
};

/* Reads and judges datagram @p i's fragment header (counting what it refuses).
 * @return 1 when the fragment may be stored, else 0. */
static int fragment_head(struct lcm_rx *rx, int i, int truncated, struct frag_head *h)
{
    const uint8_t *b = rx->buf[i];
    const int len = rx->len[i];
    if (len < LONG_HEADER) {
        rx->n.not_lcm++;
        return 0;
    }
    *h = (struct frag_head){be32(b + 4), be32(b + 8), be32(b + 12), be16(b + 16), be16(b + 18),
                            b + LONG_HEADER, len - LONG_HEADER, -1};
    if (h->no == 0) {
        const int clen = channel_at(h->data, h->dlen);
        if (clen < 0) {
            rx->n.not_lcm++;
            return 0;
        }
        h->sub = find_sub(rx, h->data);
        if (h->sub < 0) {
            rx->n.foreign++;
            return 0;
        }
        /* The claim is judged before anything is copied: 4 MB or 128 MB cost nothing here. */
        if (h->size > (uint32_t)rx->subs[h->sub].max_size || truncated) {
            return oversized(rx, h->sub);
        }
        h->data += clen + 1;
        h->dlen -= clen + 1;
    } else if (h->size > (uint32_t)rx->largest) {
        /* Not a message any subscription here could take (its channel came in fragment 0). */
        rx->n.foreign++;
        return 0;
    }
    if (h->count == 0 || h->count > LCM_RX_FRAGS_MAX || h->no >= h->count || h->size == 0 ||
        h->offset > h->size || (uint32_t)h->dlen > h->size - h->offset) {
        rx->n.fragments_bad++;
        return 0;
    }
    return 1;
}

static int on_fragment(struct lcm_rx *rx, int i, int truncated)
{
    struct frag_head h;
    if (!fragment_head(rx, i, truncated, &h)) {
        return 0;
    }
    struct lcm_rx_frag *f =
        frag_slot(rx, rx->from_addr[i], rx->from_port[i], h.seqno, h.size, h.count);
    const uint64_t bit = 1ull << h.no;
    if (f->have & bit) {
        rx->n.fragments_bad++;
        return 0;
    }
    memcpy(f->data + h.offset, h.data, (size_t)h.dlen);
    f->have |= bit;
    f->from[h.no] = (uint16_t)h.offset;
    f->to[h.no] = (uint16_t)(h.offset + (uint32_t)h.dlen);
    f->recv_utime = rx->stamp_us[i];
    if (h.no == 0) {
        f->sub = h.sub;
    }
    const uint64_t all = h.count == 64 ? ~0ull : (1ull << h.count) - 1;
    if (f->have != all) {
        return 0;
    }
    f->used = 0;
    if (!tiled(f)) {
        rx->n.fragments_bad++;
        return 0;
    }
    return deliver(rx, f->sub, f->data, (int)f->size, f->recv_utime);
}

/* One datagram of the batch: @return 1 when it completed a message that was delivered. */
static int on_datagram(struct lcm_rx *rx, int i)
{
    const uint8_t *b = rx->buf[i];
    const int len = rx->len[i];
    const int truncated = (rx->flags[i] & MSG_TRUNC) || len >= LCM_RX_DGRAM_MAX;
    rx->n.datagrams++;
    if (len < SHORT_HEADER) {
        rx->n.not_lcm++;
        return 0;
    }
    const uint32_t magic = be32(b);
    if (magic == MAGIC_LONG) {
        return on_fragment(rx, i, truncated);
    }
    if (magic != MAGIC_SHORT) {
        rx->n.not_lcm++;
        return 0;
    }
    const int clen = channel_at(b + SHORT_HEADER, len - SHORT_HEADER);
    if (clen < 0) {
        rx->n.not_lcm++;
        return 0;
    }
    const int sub = find_sub(rx, b + SHORT_HEADER);
    if (sub < 0) {
        rx->n.foreign++;
        return 0;
    }
    const int off = SHORT_HEADER + clen + 1;
    /* Unchecked: a whole datagram in the buffer costs nothing more; its handler judges it. */
    const int bound = rx->subs[sub].checked ? rx->subs[sub].max_size : LCM_RX_MSG_MAX;
    if (truncated || len - off > bound) {
        return oversized(rx, sub);
    }
    return deliver(rx, sub, b + off, len - off, rx->stamp_us[i]);
}

/* Reads up to @p want datagrams into the batch, without waiting. @return how many. */
static int refill(struct lcm_rx *rx, int want)
{
    struct mmsghdr h[LCM_RX_BATCH];
    struct iovec iov[LCM_RX_BATCH];
    struct sockaddr_in from[LCM_RX_BATCH];
    memset(h, 0, sizeof h[0] * (size_t)want);
    for (int i = 0; i < want; i++) {
        iov[i].iov_base = rx->buf[i];
        iov[i].iov_len = LCM_RX_DGRAM_MAX;
        h[i].msg_hdr.msg_iov = &iov[i];
        h[i].msg_hdr.msg_iovlen = 1;
        h[i].msg_hdr.msg_name = &from[i];
        h[i].msg_hdr.msg_namelen = sizeof from[i];
        h[i].msg_hdr.msg_control = rx->ctl[i];
        h[i].msg_hdr.msg_controllen = sizeof rx->ctl[i];
    }
    const int n = rx->fd >= 0 ? recvmmsg(rx->fd, h, (unsigned)want, MSG_DONTWAIT, NULL) : -1;
    if (n <= 0) {
        return 0;
    }
    int64_t now_us = -1;
    for (int i = 0; i < n; i++) {
        rx->len[i] = (int)h[i].msg_len;
        rx->flags[i] = h[i].msg_hdr.msg_flags;
        rx->from_addr[i] = from[i].sin_addr.s_addr;
        rx->from_port[i] = from[i].sin_port;
        rx->stamp_us[i] = -1;
        for (struct cmsghdr *c = CMSG_FIRSTHDR(&h[i].msg_hdr); c;
             c = CMSG_NXTHDR(&h[i].msg_hdr, c)) {
            if (c->cmsg_level != SOL_SOCKET) {
                continue;
            }
            if (c->cmsg_type == SO_TIMESTAMPNS) {
                struct timespec ts;
                memcpy(&ts, CMSG_DATA(c), sizeof ts);
                rx->stamp_us[i] = (int64_t)ts.tv_sec * 1000000 + ts.tv_nsec / 1000;
            } else if (c->cmsg_type == SO_RXQ_OVFL) {
                uint32_t drops;
                memcpy(&drops, CMSG_DATA(c), sizeof drops);
                /* The socket's running count: the newest is the total. */
                if ((int64_t)drops > rx->n.kernel_drops) {
                    rx->n.kernel_drops = drops;
                }
            }
        }
        if (rx->stamp_us[i] < 0) {
            now_us = now_us < 0 ? os_wall_us() : now_us;
            rx->stamp_us[i] = now_us;
        }
    }
    return n;
}

int lcm_rx_drain(struct lcm_rx *rx, int64_t limit_ns)
{
    int delivered = 0;
    for (;;) {
        const int n = refill(rx, LCM_RX_BATCH);
        for (int i = 0; i < n; i++) {
            delivered += on_datagram(rx, i);
        }
        if (n < LCM_RX_BATCH) {
            return delivered; /* the socket is empty */
        }
        if (limit_ns > 0 && os_mono_ns() >= limit_ns) {
            rx->n.drains_cut++;
            return delivered;
        }
    }
}

int lcm_rx_handle_one(struct lcm_rx *rx)
{
    /* One datagram at a time: nothing stays in the batch that poll() would not show. */
    while (refill(rx, 1) == 1) {
        if (on_datagram(rx, 0)) {
            return 1;
        }
    }
    return 0;
}
