/*
 * LCM URLs as liblcm 1.5.3 takes them, parsed in one place: the configuration's check of
 * lcm.url (config.h, cfg_lcm_url_check) and the bounded receive path (lcm_rx.h), which reads
 * udpm, both read them here. Checked without opening anything (a file:// URL would create its
 * file).
 *
 * "" is liblcm's default ($LCM_DEFAULT_URL, else udpm://239.255.76.67:7667);
 * udpm://[a.b.c.d[:port]][?ttl=N&recv_buf_size=B] with a multicast address, mpudpm:// (also
 * nports), file://PATH[?mode=r|w|a&speed=S&start_timestamp=T], memq://, tcpq://. Options are
 * separated by & or , as liblcm splits them; an unknown one is refused (liblcm only warns).
 */
#ifndef PENDULUM_LCM_URL_H
#define PENDULUM_LCM_URL_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define LCM_URL_DEFAULT_GROUP 0xEFFF4C43u  /* 239.255.76.67 */
#define LCM_URL_DEFAULT_PORT 7667

enum lcm_url_provider { LCM_URL_UDPM, LCM_URL_MPUDPM, LCM_URL_FILE, LCM_URL_MEMQ, LCM_URL_TCPQ };

struct lcm_url {
    enum lcm_url_provider provider;
    uint32_t group;         /* udpm, mpudpm: the multicast group, host order */
    uint16_t port;          /* ... its port (LCM_URL_DEFAULT_PORT when not given) */
    int ttl;                /* -1: not given */
    long recv_buf_size;     /* bytes, 0: not given */
};

/** Parses @p url (not ""). @return NULL with @p u filled, or the reason it is no LCM URL. */
const char *lcm_url_parse(const char *url, struct lcm_url *u);

#ifdef __cplusplus
}
#endif

#endif
