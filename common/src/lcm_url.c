/* LCM URLs: see pendulum/lcm_url.h. */
#include "pendulum/lcm_url.h"

#include <string.h>

/* A decimal integer in [lo, hi], the whole of [s, end). */
static int int_in(const char *s, const char *end, long lo, long hi, long *v)
{
    if (s == end || end - s > 18) {
        return 0;
    }
    long n = 0;
    for (const char *p = s; p < end; p++) {
        if (*p < '0' || *p > '9') {
            return 0;
        }
        n = n * 10 + (*p - '0');
    }
    *v = n;
    return n >= lo && n <= hi;
}

/* udpm's target: empty, or a multicast IPv4 address a.b.c.d with an optional :port. */
static const char *udpm_target(const char *s, const char *end, struct lcm_url *u)
{
    if (s == end) {
        return NULL;
    }
    const char *colon = memchr(s, ':', (size_t)(end - s));
    const char *addr_end = colon ? colon : end;
    uint32_t group = 0;
    int part = 0;
    for (const char *p = s;; part++) {
        const char *q = p;
        while (q < addr_end && *q != '.') {
            q++;
        }
        long byte;
        if (part == 4 || !int_in(p, q, 0, 255, &byte)) {
            return "the address is not an IPv4 address a.b.c.d";
        }
        group = group << 8 | (uint32_t)byte;
        if (q == addr_end) {
            break;
        }
        p = q + 1;
    }
    if (part != 3) {
        return "the address is not an IPv4 address a.b.c.d";
    }
    if (group >> 28 != 0xE) {
        return "the address is not a multicast address (224.0.0.0 to 239.255.255.255)";
    }
    u->group = group;
    long port;
    if (colon) {
        if (!int_in(colon + 1, end, 1, 65535, &port)) {
            return "the port is not in 1..65535";
        }
        u->port = (uint16_t)port;
    }
    return NULL;
}

/* One option key=value [opt, end) of provider @p u->provider. */
static const char *option(const char *opt, const char *end, struct lcm_url *u)
{
    const char *eq = memchr(opt, '=', (size_t)(end - opt));
    if (!eq) {
        return "an option is not key=value";
    }
    const size_t klen = (size_t)(eq - opt);
    const char *v = eq + 1;
    long n;
#define OPT_IS(name) (klen == strlen(name) && !strncmp(opt, name, klen))
    switch (u->provider) {
    case LCM_URL_UDPM:
    case LCM_URL_MPUDPM:
        if (OPT_IS("ttl")) {
            if (!int_in(v, end, 0, 255, &n)) {
                return "ttl must be an integer in 0..255";
            }
            u->ttl = (int)n;
        } else if (OPT_IS("recv_buf_size")) {
            if (!int_in(v, end, 1, 1L << 31, &n)) {
                return "recv_buf_size must be a positive integer (bytes)";
            }
            u->recv_buf_size = n;
        } else if (!(OPT_IS("nports") && u->provider == LCM_URL_MPUDPM)) {
            return "unknown option (udpm takes ttl and recv_buf_size)";
        }
        return NULL;
    case LCM_URL_FILE:
        if (OPT_IS("mode")) {
            if (!(end - v == 1 && (*v == 'r' || *v == 'w' || *v == 'a'))) {
                return "mode must be r, w or a";
            }
        } else if (!OPT_IS("speed") && !OPT_IS("start_timestamp")) {
            return "unknown option (file takes mode, speed and start_timestamp)";
        }
        return NULL;
    case LCM_URL_MEMQ:
    case LCM_URL_TCPQ:
        break;
    }
#undef OPT_IS
    return "this provider takes no options";
}

static const char *provider(const char *url, const char *sep, struct lcm_url *u)
{
    static const char *const names[] = {"udpm", "mpudpm", "file", "memq", "tcpq"};
    const size_t n = (size_t)(sep - url);
    for (size_t i = 0; i < sizeof names / sizeof names[0]; i++) {
        if (strlen(names[i]) == n && !strncmp(url, names[i], n)) {
            u->provider = (enum lcm_url_provider)i;
            return NULL;
        }
    }
    return "unknown provider: liblcm has udpm, mpudpm, file, memq and tcpq";
}

const char *lcm_url_parse(const char *url, struct lcm_url *u)
{
    u->group = LCM_URL_DEFAULT_GROUP;
    u->port = LCM_URL_DEFAULT_PORT;
    u->ttl = -1;
    u->recv_buf_size = 0;
    const char *sep = strstr(url, "://");
    if (!sep) {
        return "not an LCM URL (provider://target?options)";
    }
    const char *why = provider(url, sep, u);
    if (why) {
        return why;
    }
    const char *target = sep + 3;
    const char *q = strchr(target, '?');
    const char *target_end = q ? q : target + strlen(target);
    if (u->provider == LCM_URL_FILE && target == target_end) {
        return "file:// needs a path";
    }
    if (u->provider == LCM_URL_MEMQ && target != target_end) {
        return "memq:// takes no target";
    }
    if (u->provider == LCM_URL_UDPM || u->provider == LCM_URL_MPUDPM) {
        why = udpm_target(target, target_end, u);
        if (why) {
            return why;
        }
    }
    for (const char *opt = q ? q + 1 : target_end; *opt;) {
        const char *opt_end = opt + strcspn(opt, "&,");
        if (opt != opt_end && (why = option(opt, opt_end, u))) {
            return why;
        }
        opt = *opt_end ? opt_end + 1 : opt_end;
    }
    return NULL;
}
