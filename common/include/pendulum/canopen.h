/*
 * CANopen (CiA 301) frames of the drive link, pure: no sockets, no clock. The CAN bridge (the
 * NMT master and SDO client) and the drive emulator (the slave) build and parse every frame
 * here, so that both ends share one definition of the bus; daemon/can/pendulum.dbc describes
 * the same frames for cantools and daemon/can/pendulum-drive.eds the drive's dictionary.
 *
 * Identifiers (the CiA 301 predefined connection set, node id n in 1..127):
 *   NMT 0x000, SYNC 0x080, EMCY 0x080+n, TPDO1 0x180+n, RPDO1 0x200+n,
 *   SDO response 0x580+n, SDO request 0x600+n, heartbeat 0x700+n.
 * Every multi-byte field is little-endian, as CiA 301 requires.
 *
 * The process data as mapped here (fixed: the bridge writes or checks this mapping at boot):
 *   RPDO1 (master -> drive), 8 bytes: controlword 0x6040 u16, target torque 0x6071 i16,
 *     sample sequence 0x2001:00 u32 (the low 32 bits of the q8_sample_t.seq that the torque
 *     answers, so that a lockstep simulator knows which sample the command belongs to).
 *   TPDO1 (drive -> master), 8 bytes: statusword 0x6041 u16, torque actual 0x6077 i16,
 *     error code 0x603F u16, modes of operation display 0x6061 i8, and the low 8 bits of the
 *     sample sequence of the RPDO applied at the last SYNC (0x2002:00 u8).
 *   Both are synchronous (transmission type 1): the drive applies the RPDO received before a
 *   SYNC at that SYNC and answers with the TPDO after it.
 */
#ifndef PENDULUM_CANOPEN_H
#define PENDULUM_CANOPEN_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* A classic CAN data frame, 11-bit identifier, as the codec sees it (no socket types). */
struct co_frame {
    uint32_t id;       /* 11-bit identifier */
    uint8_t len;       /* data length, 0..8 */
    uint8_t data[8];
};

enum co_status {
    CO_OK = 0,
    CO_ERR_ID,         /* the identifier is not the one this decoder reads */
    CO_ERR_LEN,        /* the data length is not the frame's */
    CO_ERR_VALUE,      /* a field holds a value the protocol does not define */
    CO_ERR_NODE,       /* a node id outside 1..127 (or not ours) */
};
const char *co_status_name(enum co_status s);

#define CO_NODE_MIN 1
#define CO_NODE_MAX 127

/* Function codes of the predefined connection set (identifier = code + node id). */
#define CO_ID_NMT 0x000u
#define CO_ID_SYNC 0x080u
#define CO_FC_EMCY 0x080u
#define CO_FC_TPDO1 0x180u
#define CO_FC_RPDO1 0x200u
#define CO_FC_SDO_TX 0x580u   /* server (drive) -> client */
#define CO_FC_SDO_RX 0x600u   /* client -> server (drive) */
#define CO_FC_HEARTBEAT 0x700u

/* Object dictionary entries the link uses. */
#define CO_OD_DEVICE_TYPE 0x1000u
#define CO_OD_ERROR_REGISTER 0x1001u
#define CO_OD_SYNC_COB_ID 0x1005u
#define CO_OD_CYCLE_PERIOD 0x1006u   /* communication cycle period, us */
#define CO_OD_EMCY_COB_ID 0x1014u
#define CO_OD_IDENTITY 0x1018u
#define CO_OD_SYNC_OVERFLOW 0x1019u
#define CO_OD_CONSUMER_HB_TIME 0x1016u
#define CO_OD_PRODUCER_HB_TIME 0x1017u
#define CO_OD_RPDO1_COMM 0x1400u
#define CO_OD_RPDO1_MAP 0x1600u
#define CO_OD_TPDO1_COMM 0x1800u
#define CO_OD_TPDO1_MAP 0x1A00u
#define CO_OD_SAMPLE_SEQ 0x2001u     /* manufacturer: sample sequence of the command, u32 */
#define CO_OD_SAMPLE_SEQ_ECHO 0x2002u /* manufacturer: low 8 bits of the one applied, u8 */
#define CO_OD_WATCHDOG_TIME 0x2003u  /* manufacturer: RPDO timeout, ms, u16 (0: off) */
#define CO_OD_ERROR_CODE 0x603Fu
#define CO_OD_ABORT_CONNECTION 0x6007u /* the drive's reaction when the master's connection
                                          ends (NMT stop or pre-operational while enabled) */
#define CO_OD_CONTROLWORD 0x6040u
#define CO_OD_STATUSWORD 0x6041u
#define CO_OD_MODES_OF_OPERATION 0x6060u
#define CO_OD_MODES_DISPLAY 0x6061u
#define CO_OD_TARGET_TORQUE 0x6071u
#define CO_OD_MAX_TORQUE 0x6072u
#define CO_OD_RATED_TORQUE 0x6076u
#define CO_OD_TORQUE_ACTUAL 0x6077u
#define CO_OD_DRIVE_MODES 0x6502u

/* 0x6007 abort connection option codes (CiA 402). */
#define CO_ABORT_NONE 0
#define CO_ABORT_FAULT 1
#define CO_ABORT_DISABLE_VOLTAGE 2
#define CO_ABORT_QUICK_STOP 3

#define CO_MODE_CST 10  /* cyclic synchronous torque */

/* The PDO mapping entries (index << 16 | subindex << 8 | bits) written at boot. */
#define CO_MAP(index, sub, bits) (((uint32_t)(index) << 16) | ((uint32_t)(sub) << 8) | (bits))
#define CO_RPDO1_NMAP 3
#define CO_TPDO1_NMAP 5
extern const uint32_t co_rpdo1_map[CO_RPDO1_NMAP];
extern const uint32_t co_tpdo1_map[CO_TPDO1_NMAP];

/** @return the identifier of function code @p fc for node @p node. */
static inline uint32_t co_cob_id(uint32_t fc, int node) { return fc + (uint32_t)node; }

/* ---- NMT ---- */
enum co_nmt_cmd {
    CO_NMT_START = 0x01,
    CO_NMT_STOP = 0x02,
    CO_NMT_PRE_OPERATIONAL = 0x80,
    CO_NMT_RESET_NODE = 0x81,
    CO_NMT_RESET_COMM = 0x82,
};
/** NMT command @p cmd to @p node (0: all nodes). */
void co_nmt_encode(struct co_frame *f, enum co_nmt_cmd cmd, int node);
/** CO_ERR_VALUE for an unknown command, CO_ERR_NODE for a node above 127. */
enum co_status co_nmt_decode(const struct co_frame *f, enum co_nmt_cmd *cmd, int *node);

/* ---- SYNC ---- */
/* The SYNC counter runs 1..CO_SYNC_OVERFLOW and wraps to 1 (CiA 301 object 0x1019). */
#define CO_SYNC_OVERFLOW 240
/** SYNC with @p counter in 1..240, or without a counter (0 data bytes) for counter 0. */
void co_sync_encode(struct co_frame *f, uint8_t counter);
/** @p counter is 0 for a SYNC without counter. CO_ERR_VALUE for a counter above 240. */
enum co_status co_sync_decode(const struct co_frame *f, uint8_t *counter);
/** The counter after @p counter (1..240, wrapping; 0 starts at 1). */
uint8_t co_sync_next(uint8_t counter);

/* ---- heartbeat ---- */
enum co_nmt_state {
    CO_STATE_BOOTUP = 0x00,
    CO_STATE_STOPPED = 0x04,
    CO_STATE_OPERATIONAL = 0x05,
    CO_STATE_PRE_OPERATIONAL = 0x7F,
};
const char *co_nmt_state_name(enum co_nmt_state s);
void co_heartbeat_encode(struct co_frame *f, int node, enum co_nmt_state state);
/** @p node from the identifier; CO_ERR_VALUE for a state CiA 301 does not define. */
enum co_status co_heartbeat_decode(const struct co_frame *f, int *node,
                                   enum co_nmt_state *state);

/* ---- EMCY ---- */
struct co_emcy {
    uint16_t code;       /* emergency error code (0x0000: error reset or no error) */
    uint8_t reg;         /* error register 0x1001 (bit 0: generic error) */
    uint8_t vendor[5];   /* manufacturer-specific bytes */
};
/* Codes the link raises (CiA 301 and CiA 402). */
#define CO_EMCY_NO_ERROR 0x0000u
#define CO_EMCY_RPDO_TIMEOUT 0x8250u   /* communication: RPDO timeout */
#define CO_EMCY_HEARTBEAT 0x8130u      /* communication: life guard or heartbeat error */
#define CO_EMCY_OVERCURRENT 0x2310u    /* continuous over current (injected faults) */
#define CO_EMCY_COMMUNICATION 0x8100u  /* communication, generic: the connection to the master
                                          was aborted (NMT stop or pre-operational, 0x6007) */
void co_emcy_encode(struct co_frame *f, int node, const struct co_emcy *e);
enum co_status co_emcy_decode(const struct co_frame *f, int *node, struct co_emcy *e);

/* ---- SDO, expedited transfers only (at most 4 data bytes) ---- */
enum co_sdo_kind {
    CO_SDO_DOWNLOAD_REQ,   /* client writes index:sub = value (1..4 bytes) */
    CO_SDO_DOWNLOAD_RESP,  /* server confirms a download */
    CO_SDO_UPLOAD_REQ,     /* client reads index:sub */
    CO_SDO_UPLOAD_RESP,    /* server answers with value (1..4 bytes) */
    CO_SDO_ABORT,          /* either side aborts; value is the abort code */
};
struct co_sdo {
    enum co_sdo_kind kind;
    uint16_t index;
    uint8_t sub;
    uint8_t size;          /* data bytes of DOWNLOAD_REQ and UPLOAD_RESP, 1..4; else 0 */
    uint32_t value;        /* the data (zero-extended), or the abort code */
};
/* Abort codes (CiA 301 table 22). */
#define CO_SDO_ABORT_CMD 0x05040001u       /* client/server command specifier not valid */
#define CO_SDO_ABORT_NO_OBJECT 0x06020000u /* object does not exist */
#define CO_SDO_ABORT_READONLY 0x06010002u  /* attempt to write a read-only object */
#define CO_SDO_ABORT_LENGTH 0x06070010u    /* data type does not match, length */
#define CO_SDO_ABORT_SUB 0x06090011u       /* sub-index does not exist */
#define CO_SDO_ABORT_RANGE 0x06090030u     /* value range of parameter exceeded */
#define CO_SDO_ABORT_STATE 0x08000022u     /* not possible in the present device state */
/** Encodes @p s into the request (client kinds) or response (server kinds and the abort,
 *  which this link's server sends) frame of @p node.
 *  @return CO_ERR_VALUE for a size outside 1..4 where one is needed. */
enum co_status co_sdo_encode(struct co_frame *f, int node, const struct co_sdo *s);
/** Decodes a request (0x600+n) or a response (0x580+n); @p node from the identifier.
 *  CO_ERR_VALUE for a segmented or block transfer (not used on this link). */
enum co_status co_sdo_decode(const struct co_frame *f, int *node, struct co_sdo *s);

/* ---- PDOs ---- */
struct co_rpdo1 {
    uint16_t controlword;   /* 0x6040 */
    int16_t target_torque;  /* 0x6071, per mille of rated torque */
    uint32_t sample_seq;    /* 0x2001:00 */
};
struct co_tpdo1 {
    uint16_t statusword;    /* 0x6041 */
    int16_t torque_actual;  /* 0x6077, per mille of rated torque */
    uint16_t error_code;    /* 0x603F */
    int8_t mode_display;    /* 0x6061 */
    uint8_t sample_seq8;    /* 0x2002:00, low 8 bits of the sample applied at the last SYNC */
};
void co_rpdo1_encode(struct co_frame *f, int node, const struct co_rpdo1 *p);
enum co_status co_rpdo1_decode(const struct co_frame *f, int node, struct co_rpdo1 *p);
void co_tpdo1_encode(struct co_frame *f, int node, const struct co_tpdo1 *p);
enum co_status co_tpdo1_decode(const struct co_frame *f, int node, struct co_tpdo1 *p);

/* ---- torque scaling (per mille of rated torque <-> cart force) ---- */
struct co_scale {
    double rated_torque;      /* the motor's rated torque (0x6076), N m */
    double force_per_torque;  /* cart force per unit motor torque, N/(N m) (1/pulley radius) */
    int max_permille;         /* torque limit 0x6072, per mille */
};
/** The rig's: 0.5 N m rated, 100 N per N m (a 10 mm pulley), a limit of 900 per mille. */
void co_scale_default(struct co_scale *s);
/** @return NULL when each member is in the range of its row (canopen_config.h), else why not
 *  (in a buffer of this thread's, good until its next call). */
const char *co_scale_check(const struct co_scale *s);
/** The cart force, N, of @p permille of rated torque (exact: no limit applied). */
double co_permille_to_force(const struct co_scale *s, int permille);
/**
 * The per mille target for @p force, N: rounded to the nearest per mille, halves away from
 * zero, then clipped to +-max_permille. NaN gives 0. @p saturated (may be NULL) is set to 1 when
 * the request was clipped or NaN, else 0.
 */
int16_t co_force_to_permille(const struct co_scale *s, double force, int *saturated);

/* ---- watchdog: a deadline the caller feeds with its own clock ---- */
struct co_watchdog {
    int64_t timeout_ns;   /* <= 0: disabled, never expires */
    int64_t last_ns;      /* time of the last feed */
    int armed;            /* 0 until the first feed: nothing to miss yet */
    int expired;          /* 1 once expired, until the next feed */
};
void co_watchdog_init(struct co_watchdog *w, int64_t timeout_ns);
/** The awaited event came at @p now_ns. @return 1 if this ends an expiry (a recovery). */
int co_watchdog_feed(struct co_watchdog *w, int64_t now_ns);
/** @return 1 exactly once when @p now_ns is past last feed + timeout, else 0. */
int co_watchdog_check(struct co_watchdog *w, int64_t now_ns);
/** Stop watching (e.g. the producer was told to stop); the next feed arms it again. */
void co_watchdog_disarm(struct co_watchdog *w);

/* ---- the master's command timeout: what to send when PENDULUM_FORCE stops ---- */
enum co_hold {
    CO_HOLD_TRACK,      /* commands are fresh: send the commanded torque */
    CO_HOLD_ZERO,       /* older than zero_after, or none yet: zero torque, stay enabled */
    CO_HOLD_QUICK_STOP, /* older than quick_stop_after: quick stop */
};
const char *co_hold_name(enum co_hold h);
/** The phase for a command of age @p age_ns (< 0: no command yet, the drive is enabled and
 *  held at zero); zero_after <= quick_stop_after. */
enum co_hold co_hold_phase(int64_t age_ns, int64_t zero_after_ns, int64_t quick_stop_after_ns);

#ifdef __cplusplus
}
#endif

#endif
