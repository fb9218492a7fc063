/* The emulated drive on its socket: see drive_link.h. */
#include "drive_link.h"

/* A stalled simulator takes what waits in bounded bites, its plant steps in between. */
#define SERVICE_BURST 64

int dcan_link_open(struct can_socket *s, const struct dcan *d, const char *ifname, char *msg,
                   size_t msglen)
{
    /* What a drive listens to: NMT, SYNC, its RPDO and SDO requests, and heartbeats (the
     * master watched by 0x1016 may be any node). The rest of the bus never reaches it. */
    const int node = d->c.node;
    const struct cansock_filter filters[] = {
        {CO_ID_NMT, 0}, {CO_ID_SYNC, 0}, {co_cob_id(CO_FC_RPDO1, node), 0},
        {co_cob_id(CO_FC_SDO_RX, node), 0}, {CO_FC_HEARTBEAT, 0x780},
    };
    return cansock_open(s, ifname, filters, (int)(sizeof filters / sizeof filters[0]), 0, msg,
                        msglen) == 0
               ? 0
               : -1;
}

static void flush(struct dcan *d, struct can_socket *s)
{
    for (int i = 0; i < d->ntx; i++) {
        if (cansock_write(s, &d->tx[i]) != 0) {
            d->tx_dropped++;
        }
    }
    d->ntx = 0;
}

int dcan_link_service(struct dcan *d, struct can_socket *s, int64_t now_ns, uint32_t want_seq,
                      int *want_seen)
{
    int syncs = 0;
    for (int i = 0; i < SERVICE_BURST && cansock_fd(s) >= 0; i++) {
        struct co_frame f;
        uint32_t err_class;
        uint8_t err_data[8];
        const enum cansock_rx r = cansock_read(s, &f, &err_class, err_data);
        if (r == CANSOCK_NONE || r == CANSOCK_GONE) {
            break;
        }
        if (r != CANSOCK_FRAME) {
            continue;  /* error frames are the bridge's business; we only listen to data */
        }
        if (dcan_frame(d, &f, now_ns)) {
            syncs++;
            if (want_seen && d->applied_seq == want_seq) {
                *want_seen = 1;
            }
        }
        flush(d, s);  /* the TPDO right after its SYNC */
    }
    dcan_tick(d, now_ns);
    flush(d, s);
    return syncs;
}
