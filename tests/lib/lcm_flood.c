/*
 * The junk flood of tests/lib/lcm_flood.py, fast: short LCM messages ("LC02") of 40 random
 * bytes on one channel, sent in batches with sendmmsg, paced to --rate datagrams a second (0: as
 * fast as this process can). The Python sender tops out near 100k a second here; this one finds
 * the rate at which the receivers begin to lose samples. Prints the same JSON line.
 *
 *     pendulum-lcm-flood --channel PENDULUM_Q8 --rate 200000 --seconds 3
 *
 * The group and port are $LCM_DEFAULT_URL's (udpm://GROUP:PORT...); TTL 0, looped back.
 */
#include <arpa/inet.h>
#include <errno.h>
#include <netinet/in.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#define BATCH 64
#define DGRAM_MAX 128

static double now_s(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

static int parse_url(const char *url, struct sockaddr_in *to)
{
    const char *p = strstr(url, "://");
    if (!p) {
        return -1;
    }
    char host[64] = "239.255.76.67";
    int port = 7667;
    p += 3;
    size_t n = strcspn(p, ":?");
    if (n > 0 && n < sizeof host) {
        memcpy(host, p, n);
        host[n] = 0;
    }
    if (p[n] == ':') {
        port = atoi(p + n + 1);
    }
    memset(to, 0, sizeof *to);
    to->sin_family = AF_INET;
    to->sin_port = htons((uint16_t)port);
    return inet_pton(AF_INET, host, &to->sin_addr) == 1 ? 0 : -1;
}

int main(int argc, char **argv)
{
    const char *channel = NULL;
    double rate = -1, seconds = -1;
    int unknown = argc % 2 == 0; /* an option without its value */
    for (int i = 1; i + 1 < argc; i += 2) {
        if (!strcmp(argv[i], "--channel")) {
            channel = argv[i + 1];
        } else if (!strcmp(argv[i], "--rate")) {
            rate = atof(argv[i + 1]);
        } else if (!strcmp(argv[i], "--seconds")) {
            seconds = atof(argv[i + 1]);
        } else {
            unknown = 1; /* refused, not ignored: a caller's option must not vanish */
        }
    }
    if (unknown || !channel || strlen(channel) > 63 || rate < 0 || seconds <= 0) {
        fprintf(stderr, "usage: %s --channel NAME --rate N (0: flat out) --seconds S\n", argv[0]);
        return 2;
    }
    const char *url = getenv("LCM_DEFAULT_URL");
    struct sockaddr_in to;
    if (parse_url(url ? url : "udpm://239.255.76.67:7667", &to) != 0) {
        fprintf(stderr, "%s: cannot read the group and port of '%s'\n", argv[0], url);
        return 2;
    }
    int s = socket(AF_INET, SOCK_DGRAM, 0);
    unsigned char ttl = 0, loop = 1;
    if (s < 0 || setsockopt(s, IPPROTO_IP, IP_MULTICAST_TTL, &ttl, sizeof ttl) != 0 ||
        setsockopt(s, IPPROTO_IP, IP_MULTICAST_LOOP, &loop, sizeof loop) != 0) {
        perror("socket");
        return 1;
    }
    /* BATCH datagrams of one channel, each with its own LCM sequence number (set per send). */
    static unsigned char buf[BATCH][DGRAM_MAX];
    static struct iovec iov[BATCH];
    static struct mmsghdr msg[BATCH];
    const size_t clen = strlen(channel) + 1;
    const size_t len = 8 + clen + 40;
    srand(1);
    for (int i = 0; i < BATCH; i++) {
        const uint32_t magic = htonl(0x4C433032);
        memcpy(buf[i], &magic, 4);
        memcpy(buf[i] + 8, channel, clen);
        for (size_t k = 0; k < 40; k++) {
            buf[i][8 + clen + k] = (unsigned char)rand();
        }
        iov[i].iov_base = buf[i];
        iov[i].iov_len = len;
        msg[i].msg_hdr.msg_iov = &iov[i];
        msg[i].msg_hdr.msg_iovlen = 1;
        msg[i].msg_hdr.msg_name = &to;
        msg[i].msg_hdr.msg_namelen = sizeof to;
    }
    uint32_t seq = (uint32_t)rand();
    long long sent = 0, errors = 0;
    const double t0 = now_s(), t_end = t0 + seconds;
    for (;;) {
        const double now = now_s();
        if (now >= t_end) {
            break;
        }
        long long due = rate <= 0 ? BATCH : (long long)((now - t0) * rate) - sent;
        if (due <= 0) {
            const struct timespec ts = {0, 100000};
            nanosleep(&ts, NULL);
            continue;
        }
        const int n = due < BATCH ? (int)due : BATCH;
        for (int i = 0; i < n; i++) {
            const uint32_t q = htonl(++seq);
            memcpy(buf[i] + 4, &q, 4);
        }
        const int r = sendmmsg(s, msg, (unsigned)n, 0);
        if (r < 0) {
            errors += n;
            continue;
        }
        sent += r;
        errors += n - r;
    }
    const double dt = now_s() - t0;
    printf("{\"sent\": %lld, \"seconds\": %.3f, \"rate\": %.0f, \"errors\": %lld, "
           "\"per_channel\": {\"%s\": %lld}}\n", sent, dt, (double)sent / dt, errors, channel,
           sent);
    close(s);
    return 0;
}
